"""Frame types shared by every device: what a decoder returns and an encoder accepts.

Units are SI, angles in radians, and values are in the sensor's own axes exactly as the device reported
them. ``t`` is the gateway clock in seconds at which the frame's first byte arrived (``None`` when the
input carried no times). Frames are immutable, so a frame can be logged, compared and replayed safely.

The navigation frames (``ImuFrame``, ``GpsFrame``, ``HeadingFrame``, ``SolutionFrame``) also have a
numpy structured dtype for the batch path (``to_array``); everything else a device says (identification,
command replies, satellite status, ...) is a ``MessageFrame`` whose ``fields`` follow the device's message
table.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class ImuFrame:
    """Inertial sample: specific force (m/s^2) and angular rate (rad/s) in sensor axes.

    ``seq`` is the device's packet counter where it has one, ``t_dev`` its time tag in seconds
    (GPS time of week) where it has one. ``temperature`` is the board temperature (deg C);
    ``rate_temperature`` the three gyro temperatures and ``mag`` the magnetic field (gauss) where the
    packet carries them.
    """

    device: str
    kind: str
    t: float | None
    accel: Vec3
    gyro: Vec3
    temperature: float | None = None
    rate_temperature: Vec3 | None = None
    mag: Vec3 | None = None
    status: int = 0
    seq: int | None = None
    t_dev: float | None = None


@dataclass(frozen=True, slots=True)
class ImuDeltaFrame:
    """Integrated inertial increments over one output period: velocity (m/s) and angle (rad)."""

    device: str
    kind: str
    t: float | None
    dvel: Vec3
    dtheta: Vec3
    status: int = 0
    seq: int | None = None


@dataclass(frozen=True, slots=True)
class AttitudeFrame:
    """Attitude / navigation output of the 440 family (VG, AHRS, NAV variants): any field may be absent.

    Angles in rad, rates in rad/s, accelerations in m/s^2, velocity north/east/down in m/s, latitude and
    longitude in rad, altitude in m, ``t_dev`` GPS time of week in s.
    """

    device: str
    kind: str
    t: float | None
    roll: float | None = None
    pitch: float | None = None
    yaw: float | None = None
    gyro: Vec3 | None = None
    accel: Vec3 | None = None
    mag: Vec3 | None = None
    vel_ned: Vec3 | None = None
    lat: float | None = None
    lon: float | None = None
    alt: float | None = None
    temperature: float | None = None
    rate_temperature: Vec3 | None = None
    status: int = 0
    t_dev: float | None = None


# Navigation modes of a GPS fix, in increasing order of quality (docs/architecture.md#frames).
GPS_MODES = ("none", "init", "dead-reckoning", "2d", "3d", "dgps-2d", "dgps-3d", "base")
NO_FIX = ("none", "init")  # the modes in which a receiver's position is not a fix


@dataclass(frozen=True, slots=True)
class GpsFrame:
    """A GPS fix. Position WGS-84 (rad, m above the ellipsoid or MSL as the device gives it),
    velocity ENU (m/s), figures of merit (m), DOPs, satellites used, navigation ``mode`` (``GPS_MODES``).

    ``utc`` is POSIX seconds (UTC) where the device sent a date, ``tod`` the UTC time of day in seconds
    where it sent only a time; ``week``/``tow`` GPS time where the device sent it. ``extra`` keeps the
    fields the device sent that have no place above, so encoding the frame gives the same bytes back.
    """

    device: str
    kind: str
    t: float | None
    lat: float | None = None
    lon: float | None = None
    height: float | None = None
    vel_enu: Vec3 | None = None
    speed: float | None = None
    track: float | None = None
    hfom: float | None = None
    vfom: float | None = None
    hdop: float | None = None
    vdop: float | None = None
    pdop: float | None = None
    sats: int | None = None
    mode: str = "none"
    utc: float | None = None
    tod: float | None = None
    week: int | None = None
    tow: float | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class HeadingFrame:
    """Compass heading in rad, clockwise from north; ``true`` when referred to true north.

    ``kind`` names what the device sent (``HDM``, ``HDG``, ``HDT``); ``deviation`` and
    ``variation`` (rad, east positive) where an ``HDG`` sentence carries them. ``extra`` keeps how the
    device spelled the sentence where that differs from the usual form, so encoding the frame gives the
    same bytes back.
    """

    device: str
    kind: str
    t: float | None
    heading: float
    true: bool = False
    deviation: float | None = None
    variation: float | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class MessageFrame:
    """Anything else a device says or is told: identification, command, reply, status.

    ``kind`` is the device's own name for the message (``ID``, ``GP``, ``ss2-45``, ``=r`` ...);
    ``fields`` follow that device's message table, values in SI units.
    """

    device: str
    kind: str
    t: float | None
    fields: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class SolutionFrame:
    """A navigation solution (fused, or simulation truth): the flow's output (docs/architecture.md#data-flow).

    WGS-84 ``lat``/``lon`` (rad) and ``height`` (m above the ellipsoid); ``vel_enu`` (m/s); attitude of the
    body (x forward, y left, z up) as ``roll`` (rad, right side down positive), ``pitch`` (rad, nose up)
    and ``heading`` (rad, clockwise from true north). ``device`` names the producer (``navhil`` or
    ``truth``), ``kind`` the method (``kf``, ``ukf``, ... or ``truth``); ``aiding`` what corrected it at
    this epoch (``gps``, ``compass``, ``predicted``, ``none``); ``pos_std_enu`` the filter's 1-sigma
    position uncertainty (m) where it has one.
    """

    device: str
    kind: str
    t: float | None
    lat: float
    lon: float
    height: float
    vel_enu: Vec3
    roll: float
    pitch: float
    heading: float
    aiding: str = "none"
    pos_std_enu: Vec3 | None = None


Frame = ImuFrame | ImuDeltaFrame | AttitudeFrame | GpsFrame | HeadingFrame | MessageFrame | SolutionFrame


def with_time(frame: Frame, t: float | None) -> Frame:
    """The same frame stamped with gateway time ``t``."""
    return dataclasses.replace(frame, t=t)


def frame_to_dict(frame: Frame) -> dict[str, Any]:
    """A JSON-ready dict: ``type`` (class name) then the frame's fields, tuples as lists."""
    out: dict[str, Any] = {"type": type(frame).__name__}
    for f in dataclasses.fields(frame):
        out[f.name] = _jsonable(getattr(frame, f.name))
    return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, bytes | bytearray):
        return v.hex()
    if isinstance(v, Mapping):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, tuple | list):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and v != v:  # NaN is not JSON
        return None
    return v


# Numpy structured dtypes for the batch path. NaN marks an absent value.
IMU_DTYPE = np.dtype(
    [("t", "f8"), ("accel", "f8", 3), ("gyro", "f8", 3), ("temperature", "f8"), ("status", "u4"),
     ("seq", "i8")]
)
GPS_DTYPE = np.dtype(
    [("t", "f8"), ("lat", "f8"), ("lon", "f8"), ("height", "f8"), ("vel_enu", "f8", 3), ("hfom", "f8"),
     ("vfom", "f8"), ("hdop", "f8"), ("sats", "i4"), ("mode", "i4")]
)
HEADING_DTYPE = np.dtype([("t", "f8"), ("heading", "f8"), ("true", "?")])
SOLUTION_DTYPE = np.dtype(
    [("t", "f8"), ("lat", "f8"), ("lon", "f8"), ("height", "f8"), ("vel_enu", "f8", 3), ("roll", "f8"),
     ("pitch", "f8"), ("heading", "f8"), ("pos_std_enu", "f8", 3)]
)


def _num(v: float | None) -> float:
    return np.nan if v is None else v


def to_array(frames: Iterable[Frame], kind: type) -> np.ndarray:
    """Pack the frames of one navigation type into its structured array (others are skipped)."""
    if kind is ImuFrame:
        imus = [f for f in frames if isinstance(f, ImuFrame)]
        arr = np.zeros(len(imus), IMU_DTYPE)
        for i, imu in enumerate(imus):
            arr[i] = (_num(imu.t), imu.accel, imu.gyro, _num(imu.temperature), imu.status,
                      -1 if imu.seq is None else imu.seq)
    elif kind is GpsFrame:
        fixes = [f for f in frames if isinstance(f, GpsFrame)]
        arr = np.zeros(len(fixes), GPS_DTYPE)
        for i, fix in enumerate(fixes):
            vel = fix.vel_enu if fix.vel_enu is not None else (np.nan,) * 3
            arr[i] = (_num(fix.t), _num(fix.lat), _num(fix.lon), _num(fix.height), vel, _num(fix.hfom),
                      _num(fix.vfom), _num(fix.hdop), -1 if fix.sats is None else fix.sats,
                      GPS_MODES.index(fix.mode))
    elif kind is HeadingFrame:
        headings = [f for f in frames if isinstance(f, HeadingFrame)]
        arr = np.zeros(len(headings), HEADING_DTYPE)
        for i, hdg in enumerate(headings):
            arr[i] = (_num(hdg.t), hdg.heading, hdg.true)
    elif kind is SolutionFrame:
        sols = [f for f in frames if isinstance(f, SolutionFrame)]
        arr = np.zeros(len(sols), SOLUTION_DTYPE)
        for i, sol in enumerate(sols):
            std = sol.pos_std_enu if sol.pos_std_enu is not None else (np.nan,) * 3
            arr[i] = (_num(sol.t), sol.lat, sol.lon, sol.height, sol.vel_enu, sol.roll, sol.pitch,
                      sol.heading, std)
    else:
        raise TypeError(f"no array layout for {kind.__name__}")
    return arr
