"""Initial alignment: the INS's first position, velocity, attitude (and, at rest, gyro drift).

At a GPS fix the ``Aligner`` decides:

- static (GPS speed under ``static_speed`` and the accelerometers steady over ``window`` s): levelling
  from the mean specific force (at rest f^b = C_n^b [0, 0, g]: roll = atan2(fy, fz), pitch =
  atan2(fx, hypot(fy, fz))), heading from the compass's circular mean over the window (magnetic plus
  declination), gyro drift from the mean angular rate minus the earth rate at that attitude;
- moving (GPS speed over ``moving_speed``): heading from the GPS track, pitch from the climb angle of the
  GPS velocity, roll 0 (a car's roll is small), or the compass heading if ``heading_source`` says so
  (magnetic plus the declination from the configuration);
- otherwise: wait for the next fix.

Everything in body axes (x forward, y left, z up) after the sensor -> body ``mount``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusion import earth
from fusion.ins import IMU440_TO_BODY, dcm, nav_state

Array = NDArray[np.float64]
DEG = math.pi / 180.0


@dataclass(frozen=True)
class AlignConfig:
    """Speeds in m/s, times in s, angles in rad. ``heading_source``: "auto" (compass at rest,
    GPS track when moving), "compass" or "gps". The ``*_std`` are the 1-sigma uncertainties the filter
    starts with."""

    heading_source: str = "auto"
    window: float = 10.0
    static_speed: float = 0.3
    static_accel_std: float = 0.5
    moving_speed: float = 3.0
    level_std: float = 1.0 * DEG
    compass_heading_std: float = 3.0 * DEG
    track_heading_std: float = 2.0 * DEG
    moving_level_std: float = 2.0 * DEG
    static_gyro_bias_std: float = 0.05 * DEG
    position_std: tuple[float, float, float] = (3.0, 3.0, 5.0)
    static_velocity_std: float = 0.1
    moving_velocity_std: float = 0.2

    def __post_init__(self) -> None:
        if self.heading_source not in ("auto", "compass", "gps"):
            raise ValueError(f"heading_source must be auto, compass or gps, not {self.heading_source!r}")


@dataclass(frozen=True)
class Alignment:
    """The result: navigation state (``fusion.ins`` layout) and its 1-sigma uncertainties (position m ENU,
    velocity m/s, attitude rad as psi_e, psi_n, psi_u, gyro drift rad/s or None for the turn-on spread);
    ``mode`` "static" or "moving"."""

    nav: Array
    pos_std: tuple[float, float, float]
    vel_std: tuple[float, float, float]
    att_std: tuple[float, float, float]
    gyro_bias_std: float | None
    mode: str


def circular_mean(angles: ArrayLike) -> float:
    """Mean direction (rad, [0, 2 pi)) of angles."""
    a = np.asarray(angles, dtype=float)
    return math.atan2(np.sin(a).mean(), np.cos(a).mean()) % (2 * math.pi)


class Aligner:
    """Collects the IMU samples and compass headings of the last ``window`` s until a fix aligns.
    ``declination`` (rad, east positive) turns the compass's magnetic headings into true ones."""

    def __init__(self, config: AlignConfig = AlignConfig(), mount: ArrayLike = IMU440_TO_BODY,
                 declination: float = 0.0) -> None:
        self.config = config
        self.declination = declination
        self.mount = np.asarray(mount, dtype=float)
        self._imu: deque[tuple[float, Array, Array]] = deque()
        self._headings: deque[tuple[float, float]] = deque()

    def add_imu(self, t: float, accel: ArrayLike, gyro: ArrayLike) -> None:
        """One IMU sample (sensor axes; m/s^2, rad/s) at ``t`` (s)."""
        self._imu.append((t, np.asarray(accel, dtype=float), np.asarray(gyro, dtype=float)))
        while self._imu and self._imu[0][0] < t - self.config.window:
            self._imu.popleft()

    def add_heading(self, t: float, heading: float, true: bool) -> None:
        """One compass reading (rad, clockwise from north; ``true`` False: magnetic)."""
        self._headings.append((t, heading if true else heading + self.declination))
        while self._headings and self._headings[0][0] < t - self.config.window:
            self._headings.popleft()

    def align(self, lat: float, lon: float, height: float, vel_enu: ArrayLike) -> Alignment | None:
        """Try to align at a fix (rad, rad, m, ENU m/s, already brought to the newest sample's time)."""
        c = self.config
        vel = np.asarray(vel_enu, dtype=float)
        speed = float(np.hypot(vel[0], vel[1]))
        if speed < c.static_speed and len(self._imu) > 1:
            return self._static(lat, lon, height)
        if speed > c.moving_speed:
            return self._moving(lat, lon, height, vel, speed)
        return None

    def _compass(self) -> float | None:
        return circular_mean([h for _, h in self._headings]) if self._headings else None

    def _static(self, lat: float, lon: float, height: float) -> Alignment | None:
        c = self.config
        f = np.array([s[1] for s in self._imu]) @ self.mount.T
        w = np.array([s[2] for s in self._imu]) @ self.mount.T
        if np.linalg.norm(f.std(axis=0)) > c.static_accel_std:
            return None
        heading = self._compass() if c.heading_source != "gps" else None
        if heading is None:
            return None  # at rest only the compass can give a heading
        fm = f.mean(axis=0)
        roll = math.atan2(fm[1], fm[2])
        pitch = math.atan2(fm[0], math.hypot(fm[1], fm[2]))
        nav = nav_state(lat, lon, height, (0.0, 0.0, 0.0), roll, pitch, heading)
        nav[13:16] = w.mean(axis=0) - dcm(nav).T @ earth.earth_rate_enu(lat)
        return Alignment(nav, c.position_std, (c.static_velocity_std,) * 3,
                         (c.level_std, c.level_std, c.compass_heading_std), c.static_gyro_bias_std, "static")

    def _moving(self, lat: float, lon: float, height: float, vel: Array, speed: float) -> Alignment | None:
        c = self.config
        if c.heading_source == "compass":
            heading, std = self._compass(), c.compass_heading_std
            if heading is None:
                return None
        else:
            heading, std = math.atan2(vel[0], vel[1]) % (2 * math.pi), c.track_heading_std
        pitch = math.atan2(vel[2], speed)
        nav = nav_state(lat, lon, height, vel, 0.0, pitch, heading)
        return Alignment(nav, c.position_std, (c.moving_velocity_std,) * 3,
                         (c.moving_level_std, c.moving_level_std, std), None, "moving")
