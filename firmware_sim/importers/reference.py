"""What every import shares: a real drive's reference track as a ``Truth``, its IMU as the samples an
IMU-440 reports, and the synthesised GPS and compass, put together into a ``streams.Drive``.

The reference is a GNSS(-RTK) track: position and velocity only. Its heading is the course over ground
where the car moves faster than ``MIN_SPEED`` and is held (back-filled before the first move) where it
is slower; roll, pitch and the inertial quantities (specific force, angular rate, acceleration) are not
in it and are NaN. The GPS is the reference sampled at 1 Hz with the Superstar II's error model
(``gps_model.SUPERSTAR2``, fix from the start: the recording begins with one); the compass is the
reference heading with the KVH C100's error model (``compass_model.KVH_C100``; declination taken as 0,
so its magnetic heading is the true one plus the compass's errors).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from firmware_sim.compass_model import KVH_C100, compass_headings
from firmware_sim.errors import IMU440, ImuSamples
from firmware_sim.gps_model import SUPERSTAR2, gps_fixes
from firmware_sim.segments import Scenario, Start
from firmware_sim.streams import Drive, assemble, solution
from firmware_sim.trajectory import Truth

Array = NDArray[np.float64]
MIN_SPEED = 1.0  # m/s: below this the course over ground says nothing about the heading
IMPORT_GPS = dataclasses.replace(SUPERSTAR2, ttff=0.0)
BOARD_TEMPERATURE = 25.0  # deg C: no temperature in the recordings
G = 9.80665


class DatasetError(ValueError):
    """A dataset that cannot be read; the message names the file and what is wrong (one line)."""


def check_finite(rows: Array, path: Any, first_line: int) -> None:
    """Refuse a table with a value that is not a finite number (``nan``, ``inf``, an empty cell), naming
    the first line with one (``first_line``: the file's line number, from 1, of ``rows[0]``): such a
    value would reach the encoders of the devices' packets, which have no way to carry it."""
    bad = np.flatnonzero(~np.isfinite(rows.reshape(len(rows), -1)).all(axis=1))
    if len(bad):
        raise DatasetError(f"{path}: line {first_line + int(bad[0])}: a value that is not a finite number")


def reference_truth(name: str, t: Array, lat: Array, lon: Array, height: Array, vel_enu: Array) -> Truth:
    """A ``Truth`` of a reference track: ``t`` (s), geodetic ``lat``/``lon`` (rad), ``height`` (m),
    ``vel_enu`` (m/s)."""
    speed = np.hypot(vel_enu[:, 0], vel_enu[:, 1])
    moving = speed > MIN_SPEED
    if not moving.any():
        raise DatasetError(f"{name}: the reference never moves faster than {MIN_SPEED} m/s")
    course = np.arctan2(vel_enu[:, 0], vel_enu[:, 1])  # clockwise from north
    idx = np.maximum.accumulate(np.where(moving, np.arange(len(t)), -1))
    idx[idx < 0] = np.argmax(moving)
    heading = np.unwrap(course[idx])
    yaw = 0.5 * np.pi - heading  # continuous: the compass model interpolates it
    distance = np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))]
    nan1, nan3 = np.full(len(t), np.nan), np.full((len(t), 3), np.nan)
    scenario = Scenario(name=name, start=Start(lat=float(lat[0]), lon=float(lon[0]), height=float(height[0]),
                                               heading=float(heading[0] % (2 * np.pi))), segments=())
    rate = float(1.0 / np.median(np.diff(t)))
    return Truth(scenario, rate, t, lat, lon, height, vel_enu, nan3, nan1, nan1, yaw, speed, distance, nan3,
                 nan3)


def imu_samples(t: Array, accel: Array, gyro: Array) -> ImuSamples:
    """Specific force (m/s^2) and rate (rad/s) already in IMU-440 axes as the unit reports them: saturated
    at its physical range and on the S1 packet's grid; the board temperature is ``BOARD_TEMPERATURE``."""
    out = []
    saturated = np.zeros(len(t), bool)
    for x, e in ((accel, IMU440.accel), (gyro, IMU440.gyro)):
        saturated |= np.any(np.abs(x) > e.full_scale, axis=1)
        out.append(np.round(np.clip(x, -e.full_scale, e.full_scale) / e.resolution) * e.resolution)
    temp = np.full(len(t), BOARD_TEMPERATURE)
    return ImuSamples(t, out[0], out[1], temp, np.repeat(temp[:, None], 3, axis=1), saturated)


def imported_drive(truth: Truth, imu: ImuSamples, utc0: float, seed: int, metadata: dict[str, Any]) -> Drive:
    """The drive: GPS and compass synthesised from ``truth`` (unit ``seed``), all three devices streaming."""
    s_gps, s_cmp = (int(s) for s in np.random.SeedSequence(seed).generate_state(2))
    gps = gps_fixes(truth, IMPORT_GPS, seed=s_gps)
    compass = compass_headings(truth, KVH_C100, seed=s_cmp)
    meta = {"seed": seed, "duration": float(imu.t[-1]),
            "synthesised": "GPS #20: the reference at 1 Hz with Superstar II noise (firmware_sim."
                           "gps_model.SUPERSTAR2, first fix at once); compass $HCHDM: the reference heading "
                           f"(course over ground above {MIN_SPEED} m/s, held below) with KVH C100 noise "
                           "(compass_model.KVH_C100, declination 0); IMU-440 board and rate temperatures "
                           f"{BOARD_TEMPERATURE} deg C; S1 packet counter; truth roll and pitch (NaN: not "
                           "in the reference)", **metadata}
    return assemble(solution(truth), imu, gps, compass, utc0, meta)
