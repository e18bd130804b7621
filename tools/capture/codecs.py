"""Payloads of a capture's messages: frames to protobuf messages (navhil's own ``navhil.Imu`` and
``navhil.Heading``, Foxglove's ``LocationFix``, ``PoseInFrame``, ``Log``, ``FrameTransform``) and the
ways back, the body attitude as a quaternion, and a CAN frame as its candump text (``18F02A80#0011...``).

A message's ``timestamp`` is the POSIX time (ns) of its log time; a pose is in a local ENU frame around
an origin (the capture's first solution), the body x forward, y left, z up.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from typing import Any

import can
import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

from drivers import attitude
from drivers.frames import GpsFrame, HeadingFrame, ImuFrame, SolutionFrame
from tools.capture.schemas import Heading, Imu

LOG_LEVELS = {"debug": Log.DEBUG, "info": Log.INFO, "warning": Log.WARNING, "error": Log.ERROR}
# the protobuf class of each schema a capture's decoded channels use, by its MCAP schema name
MESSAGE_CLASSES = {"navhil.Imu": Imu, "navhil.Heading": Heading, "foxglove.LocationFix": LocationFix,
                   "foxglove.PoseInFrame": PoseInFrame, "foxglove.Log": Log,
                   "foxglove.FrameTransform": FrameTransform}


def stamp(msg: Any, t_ns: int) -> None:
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(t_ns, 1_000_000_000)


def _vec(target: Any, v: Iterable[float]) -> None:
    target.x, target.y, target.z = v


def imu_message(f: ImuFrame, t_ns: int) -> Imu:
    msg = Imu(device=f.device, kind=f.kind, status=f.status)
    stamp(msg, t_ns)
    _vec(msg.accel, f.accel)
    _vec(msg.gyro, f.gyro)
    if f.temperature is not None:
        msg.temperature = f.temperature
    if f.seq is not None:
        msg.seq = f.seq
    if f.t_dev is not None:
        msg.t_dev = f.t_dev
    return msg


_FULL_IMU = struct.Struct("<BBBdBdBdBBBdBdBd")  # accel and gyro, every component set: 2 x (tag, 27, 3 x)
_TAG_DOUBLE = {1: b"\x09", 2: b"\x11", 3: b"\x19"}
_U64 = 1 << 64


_SMALL_VARINTS = [bytes((n,)) if n < 0x80 else bytes(((n & 0x7F) | 0x80, n >> 7)) for n in range(1 << 14)]


def _varint(n: int) -> bytes:
    """A protobuf varint of ``n`` (an int64 below zero as its 64-bit two's complement)."""
    if n < 0:
        n += _U64
    if n < 0x4000:
        return _SMALL_VARINTS[n]
    if n < 1 << 35:  # a timestamp's nanoseconds, a 16-bit counter
        if n < 1 << 21:
            return bytes(((n & 0x7F) | 0x80, (n >> 7 & 0x7F) | 0x80, n >> 14))
        if n < 1 << 28:
            return bytes(((n & 0x7F) | 0x80, (n >> 7 & 0x7F) | 0x80, (n >> 14 & 0x7F) | 0x80, n >> 21))
        return bytes(((n & 0x7F) | 0x80, (n >> 7 & 0x7F) | 0x80, (n >> 14 & 0x7F) | 0x80,
                      (n >> 21 & 0x7F) | 0x80, n >> 28))
    out = bytearray()
    while n >= 0x80:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


_seconds: list[Any] = [None, b""]  # the last timestamp's seconds and their field, reused within a second


def _pb_string(tag: int, s: str) -> bytes:
    b = s.encode()
    return bytes((tag,)) + _varint(len(b)) + b if b else b""


def _pb_vector(tag: int, v: Any) -> bytes:
    # a proto3 double is left out when its bits are zero (0.0), so -0.0 is written
    body = b"".join(_TAG_DOUBLE[i] + struct.pack("<d", c)
                    for i, c in enumerate(v, 1) if c != 0.0 or math.copysign(1.0, c) < 0)
    return bytes((tag,)) + _varint(len(body)) + body


_imu_names: dict[tuple[str, str], bytes] = {}


def imu_bytes(f: ImuFrame, t_ns: int) -> bytes:
    """``imu_message(f, t_ns).SerializeToString()``, the same bytes, without building the message: the
    fields in number order, each as protobuf writes it (tests/test_mcap_records.py holds the two
    together)."""
    status, seq = f.status, f.seq
    if not 0 <= status < 1 << 32 or (seq is not None and not -(1 << 63) <= seq < 1 << 63):
        return imu_message(f, t_ns).SerializeToString()  # out of range: protobuf's own error
    sec, nanos = divmod(t_ns, 1_000_000_000)
    if sec != _seconds[0]:
        _seconds[0], _seconds[1] = sec, b"\x08" + _varint(sec) if sec else b""
    ts = _seconds[1] + b"\x10" + _varint(nanos) if nanos else _seconds[1]
    names = _imu_names.get((f.device, f.kind))
    if names is None:
        names = _imu_names[(f.device, f.kind)] = _pb_string(0x12, f.device) + _pb_string(0x1A, f.kind)
    (ax, ay, az), (gx, gy, gz) = f.accel, f.gyro
    if ax and ay and az and gx and gy and gz:
        vectors = _FULL_IMU.pack(0x22, 27, 0x09, ax, 0x11, ay, 0x19, az,
                                 0x2A, 27, 0x09, gx, 0x11, gy, 0x19, gz)
    else:
        vectors = _pb_vector(0x22, f.accel) + _pb_vector(0x2A, f.gyro)
    out = [b"\x0a", _varint(len(ts)), ts, names, vectors]
    if f.temperature is not None:
        out.append(struct.pack("<Bd", 0x31, f.temperature))
    if status:
        out.append(b"\x38" + _varint(int(status)))
    if seq is not None:
        out.append(b"\x40" + _varint(int(seq)))
    if f.t_dev is not None:
        out.append(struct.pack("<Bd", 0x49, f.t_dev))
    return b"".join(out)


def heading_message(f: HeadingFrame, t_ns: int) -> Heading:
    msg = Heading(device=f.device, kind=f.kind, heading=f.heading, true_north=f.true)
    stamp(msg, t_ns)
    if f.deviation is not None:
        msg.deviation = f.deviation
    if f.variation is not None:
        msg.variation = f.variation
    return msg


def _covariance(msg: LocationFix, std_enu: Iterable[float | None]) -> None:
    std = [math.nan if s is None else s for s in std_enu]
    if all(math.isfinite(s) for s in std):
        msg.position_covariance.extend([std[0] ** 2, 0, 0, 0, std[1] ** 2, 0, 0, 0, std[2] ** 2])
        msg.position_covariance_type = LocationFix.DIAGONAL_KNOWN


def gps_message(f: GpsFrame, t_ns: int) -> LocationFix:
    msg = LocationFix(frame_id=f.device, latitude=math.degrees(f.lat), longitude=math.degrees(f.lon),
                      altitude=f.height if f.height is not None else math.nan)
    stamp(msg, t_ns)
    if f.hfom is not None:
        h = f.hfom / math.sqrt(2.0)  # HFOM is the horizontal 1-sigma radius: split over east and north
        _covariance(msg, (h, h, f.vfom))
    if f.vel_enu is not None:
        _vec(msg.velocity, f.vel_enu)
    if f.track is not None:
        msg.heading = f.track
    msg.metadata.add(key="mode", value=f.mode)
    if f.sats is not None:
        msg.metadata.add(key="sats", value=str(f.sats))
    return msg


def solution_fix(s: SolutionFrame, t_ns: int) -> LocationFix:
    msg = LocationFix(frame_id=s.kind, latitude=math.degrees(s.lat), longitude=math.degrees(s.lon),
                      altitude=s.height, heading=s.heading)
    stamp(msg, t_ns)
    _vec(msg.velocity, s.vel_enu)
    if s.pos_std_enu is not None:
        _covariance(msg, s.pos_std_enu)
    msg.metadata.add(key="aiding", value=s.aiding)
    return msg


def solution_pose(s: SolutionFrame, t_ns: int, origin: tuple[float, float, float]) -> PoseInFrame:
    from fusion.earth import llh_to_enu  # the one LLH -> ENU in the project

    msg = PoseInFrame(frame_id="enu")
    stamp(msg, t_ns)
    _vec(msg.pose.position, np.asarray(llh_to_enu(s.lat, s.lon, s.height, *origin)).reshape(3))
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = attitude.quaternion(s.roll, s.pitch, s.heading)
    return msg


def can_text(msg: can.Message) -> bytes:
    """A CAN frame as its candump text (``18F02A80#0011...``, ``123#R``): replayable and readable."""
    ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
    body = "R" if msg.is_remote_frame else msg.data.hex().upper()
    return f"{ident}#{body}".encode()


def can_message(t: float, data: bytes) -> can.Message:
    """``can_text``'s inverse, the frame received at ``t`` (s)."""
    ident, _, body = data.decode("ascii").partition("#")
    remote = body == "R"
    return can.Message(timestamp=t, arbitration_id=int(ident, 16), is_extended_id=len(ident) > 3,
                       is_remote_frame=remote, data=b"" if remote else bytes.fromhex(body))
