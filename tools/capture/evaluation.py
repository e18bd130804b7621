"""A capture's frames and truth through the fusion methods' GPS outages: what ``navhil evaluate`` prints
and ``navhil batch --run evaluate`` gathers. Per outage (GPS removed, the compass kept) and method the
maximum and RMS horizontal error against the capture's ``/truth/*``, and their means.

Outage starts that are given must fit: from the navigator's alignment (before it no method has a
solution) to the end of the capture and its truth, one after the other. Anything else is refused before
the methods run; the message names the span and the latest start that fits. A method without a
solution in an outage (an IMU gap, say) has NaN there. A method with the wheel-speed aid (``-odo``) needs
the vehicle's wheel speed in the capture (J1939 CCVS1 on ``/can/raw``, decoded with the rest of the
frames); a capture without it is refused before any method runs. With ``imu_noise="auto"`` the filters'
IMU noise is identified from the capture's standstill before the navigator aligns at rest
(``fusion.imu_noise``) instead of the IMU-440 datasheet's.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from drivers import speed
from drivers.frames import Frame, GpsFrame, ImuFrame, MessageFrame
from fusion import imu_noise as identification
from fusion import methods as registry
from fusion import navigator, outages
from tools.capture import CAN_DEVICE
from tools.capture.codecs import can_message_or_none
from tools.capture.reader import Capture
from tools.errors import UserError


def check_starts(path: str | Path, starts: Sequence[float], length: float, span: float,
                 aligned: float | None) -> None:
    """Refuse outages (starts in s from the capture's start, ``length`` s each) that do not fit: ones that
    start before the navigator aligns (``aligned``, None: never), run past ``span`` (s of frames and
    truth both) or overlap another."""
    if aligned is None:
        raise UserError(f"{path}: the navigator never aligns (no usable GPS fix), so no method has a "
                        "solution to lose in an outage")
    earliest, latest = math.ceil(aligned * 10.0) / 10.0, math.floor((span - length) * 10.0) / 10.0
    if span - length < aligned:
        raise UserError(f"{path} has solutions from {aligned:.1f} to {span:.1f} s: too short for a "
                        f"{length:g} s outage")
    for s in starts:
        if s < aligned:
            raise UserError(f"the outage at {s:g} s starts before the navigator aligns at {aligned:.1f} s "
                            f"(its first usable GPS fix): give starts from {earliest:g} to {latest:g} s")
        if s + length > span + 1e-9:
            raise UserError(f"the {length:g} s outage at {s:g} s runs past the end of {path} (0 to "
                            f"{span:.1f} s): the latest start that fits is {latest:g} s")
    for a, b in itertools.pairwise(sorted(starts)):
        if b < a + length:
            raise UserError(f"the outages at {a:g} and {b:g} s overlap ({length:g} s each): give starts at "
                            f"least {length:g} s apart")


def has_wheel_speed(frames: Sequence[Frame]) -> bool:
    """Some frame carries a wheel speed the navigator's wheel-speed aid takes (not "not available")."""
    return any(type(f) is MessageFrame and f.kind in navigator.SPEED_KINDS
               and f.fields.get("wheel_speed") is not None for f in frames)


def check_wheel_speed(path: str | Path, methods: Sequence[str], frames: Sequence[Frame],
                      source: speed.SpeedSource | None = None) -> None:
    """Refuse ``-odo`` methods for a capture without a wheel speed: one line naming them."""
    need = [m for m in methods if registry.uses_wheel_speed(m)]
    if need and not has_wheel_speed(frames):
        what = (source or speed.Ccvs1Speed()).describe()
        raise UserError(f"{path} has no wheel speed ({what} on /can/raw) for {', '.join(need)}: "
                        "record the vehicle's CAN bus (navhil log --can), name its speed source "
                        "(--config with [odometer]), or leave out the -odo methods")


def with_speed_source(path: str | Path, frames: list[Frame], source: speed.SpeedSource) -> list[Frame]:
    """The capture's frames with the vehicle speed of ``source`` in place of CCVS1's: each message of
    ``/can/raw`` through ``source.frames``, as the live recorder passes each one it receives."""
    if isinstance(source, speed.Ccvs1Speed):
        return frames
    with Capture(path) as c:
        msgs = (can_message_or_none(t, data) for t, data in c.raw(CAN_DEVICE))
        found = [f for m in msgs if m is not None for f in source.frames(m, ())]  # no frame: no speed
    kept = [f for f in frames if not (type(f) is MessageFrame and f.kind == navigator.WHEEL_SPEED)]
    return list(heapq.merge(kept, found, key=lambda f: -math.inf if f.t is None else f.t))


IMU_NOISE = ("imu440", "auto")  # the filters' IMU noise: the datasheet's, or identified at the standstill
MOVING = 0.5  # m/s: a GPS fix this fast ends the standstill


def identified_noise(frames: Sequence[Frame], config: navigator.NavConfig
                     ) -> tuple[navigator.NavConfig, dict[str, Any]]:
    """``config`` with the IMU noise identified from the standstill around the navigator's alignment at
    rest (up to the first fix that moves), and what was identified (JSON-ready); ``config`` unchanged,
    and the reason, when the navigator aligns moving or the stop is too short."""
    nav = navigator.Navigator("kf", config)
    aligned = None
    for f in frames:
        nav.step(f)
        if nav.alignment is not None:
            aligned = f.t
            break
    if aligned is None or nav.alignment is None or nav.alignment.mode != "static":
        return config, {"identified": False, "reason": "the navigator does not align at rest"}
    moving = next((f.t for f in frames if type(f) is GpsFrame and f.t is not None and f.t > aligned
                   and f.vel_enu is not None and math.hypot(*f.vel_enu[:2]) > MOVING), math.inf)
    imu = [f for f in frames if type(f) is ImuFrame and f.t is not None and f.t < moving]
    t = np.array([f.t for f in imu])
    accel, gyro = np.array([f.accel for f in imu]), np.array([f.gyro for f in imu])
    span = identification.still_span(t, accel, gyro, aligned, config.imu_rate, moving)
    if span is None:
        return config, {"identified": False, "reason": f"under {identification.MIN_SECONDS:g} s at rest "
                                                       "where the navigator aligns"}
    found = identification.identify(t, accel, gyro, span, config.imu_rate, config.imu)
    return dataclasses.replace(config, imu=found.noise), {"identified": True, **found.as_dict()}


RATE_TOLERANCE = 0.01  # an IMU within 1 % of the navigator's rate is taken at that nominal rate


def nav_config(metadata: dict[str, Any]) -> navigator.NavConfig:
    """The navigator's settings for a capture: the compass declination (``declination_deg``, east
    positive), IMU mounting (``imu_mount``: C_s^b rows) and the vehicle's forward axis in body axes
    (``vehicle_mount_deg``: pitch, yaw; the vehicle constraints hold from the start) its producer
    recorded, over the defaults."""
    fields: dict[str, Any] = {}
    try:
        if "declination_deg" in metadata:
            fields["declination"] = math.radians(float(metadata["declination_deg"]))
        if "imu_mount" in metadata:
            fields["mount"] = tuple(tuple(float(x) for x in row) for row in metadata["imu_mount"])
        if "vehicle_mount_deg" in metadata:
            pitch, yaw = (math.radians(float(x)) for x in metadata["vehicle_mount_deg"])
            fields["vehicle_mount"] = (pitch, yaw)
    except (TypeError, ValueError):
        raise UserError("the capture's declination_deg / imu_mount / vehicle_mount_deg metadata is "
                        "malformed") from None
    return navigator.NavConfig(**fields)


def load(path: str | Path, damage: list[dict[str, Any]] | None = None
         ) -> tuple[list[Frame], np.ndarray, navigator.NavConfig]:
    """A capture's frames, truth and navigator settings; one clear error when it has no truth. The
    damaged parts the reading skipped go into ``damage`` when a list is given."""
    with Capture(path) as c:
        truth = c.solutions("truth")
        if len(truth) < 2:
            raise UserError(f"{path} has no /truth/* channels: evaluation needs a reference "
                            "(navhil simulate and navhil import write one)")
        frames = list(c.frames())
        config = nav_config(c.metadata)
        if damage is not None:
            damage.extend(c.damage())
    if not frames:
        raise UserError(f"{path}: no device frames decode from its raw channels")
    rate = navigator.imu_rate(frames)
    if rate is not None and abs(rate / config.imu_rate - 1.0) > RATE_TOLERANCE:
        config = config.at_rate(rate)  # e.g. an imported 120 Hz IMU; near 100 Hz: the nominal rate
    return frames, truth, config


def evaluate_capture(path: str | Path, methods: Sequence[str] = ("kf", "ukf"), length: float = 45.0,
                     starts: Sequence[float] | str = "auto", count: int = 8,
                     keep_solutions: bool = False, imu_noise: str = "imu440",
                     speed_source: speed.SpeedSource | None = None) -> dict[str, Any]:
    """The ``--json`` result for one capture (also what ``navhil batch --run evaluate`` gathers).
    ``starts``: outage starts (s from the capture's start), or "auto" (``count`` spread over the drive)
    or "real" (the capture's own GPS outages, each stretched to at least ``length`` s, those that then
    fit in the capture). Given starts that do not fit are refused (``check_starts``) before any method
    runs. ``imu_noise``: "imu440" (the datasheet's) or "auto" (identified at the capture's first
    standstill, ``identified_noise``; the result's "imu_noise" says what was found). ``speed_source``:
    where the ``-odo`` methods' vehicle speed is on ``/can/raw`` (None: J1939 CCVS1)."""
    if imu_noise not in IMU_NOISE:
        raise UserError(f"--imu-noise must be one of {', '.join(IMU_NOISE)}, not {imu_noise!r}")
    damage: list[dict[str, Any]] = []
    frames, truth, config = load(path, damage)
    if speed_source is not None:
        frames = with_speed_source(path, frames, speed_source)
    check_wheel_speed(path, methods, frames, speed_source)
    identified = None
    if imu_noise == "auto":
        config, identified = identified_noise(frames, config)
    t0 = next(f.t for f in frames if f.t is not None)
    t_end = max(f.t for f in frames if f.t is not None)
    span = min(t_end, float(truth["t"][-1])) - t0  # where both the methods and their truth are
    lengths: float | list[float] = length
    fix_times = outages.gps_fix_times(frames) - t0
    if starts == "auto" or starts is None:
        starts = outages.auto_outages(t_end - t0, fix_times, length, count)
    elif starts == "real":  # a stretched outage must fit too, or its error would be of a shorter one
        found = [(s, n) for s, n in outages.real_outages(fix_times, length) if s + n <= span]
        starts, lengths = [s for s, _ in found], [n for _, n in found]
    else:
        aligned = outages.alignment_time(frames, config)
        check_starts(path, starts, length, span, None if aligned is None else aligned - t0)
    if not starts:
        raise UserError(f"{path}: no room for a {length:g} s outage with enough GPS before it "
                        "(or no real outage); give --outages explicitly")
    result = outages.evaluate(frames, truth, list(starts), list(methods), lengths, config,
                              keep_solutions=keep_solutions)
    result["capture"] = str(path)
    result["t0"] = t0
    if identified is not None:
        result["imu_noise"] = identified
    if damage:  # parts of the capture skipped as damaged (each told on stderr too)
        result["damage"] = damage
    if keep_solutions:
        result["truth"] = truth
    return result
