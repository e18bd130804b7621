"""Payloads of a capture's messages: frames to protobuf messages (navhil's own ``navhil.Imu`` and
``navhil.Heading``, Foxglove's ``LocationFix``, ``PoseInFrame``, ``Log``, ``FrameTransform``) and the
ways back, the body attitude as a quaternion, and a CAN frame as its candump text (``18F02A80#0011...``).

A message's ``timestamp`` is the POSIX time (ns) of its log time; a pose is in a local ENU frame around
an origin (the capture's first solution), the body x forward, y left, z up.
"""

from __future__ import annotations

import math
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
