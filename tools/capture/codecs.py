"""Payloads of a capture's messages: frames to protobuf messages (navhil's own ``navhil.Imu`` and
``navhil.Heading``, Foxglove's ``LocationFix``, ``PoseInFrame``, ``Log``, ``FrameTransform``) and the
ways back, the body attitude as a quaternion, and a CAN frame as its candump text (``18F02A80#0011...``).

A message's ``timestamp`` is the POSIX time (ns) of its log time; a pose is in a local ENU frame around
an origin (the capture's first solution), the body x forward, y left, z up.
"""

from __future__ import annotations

import json
import json.encoder
import math
from collections.abc import Collection, Iterable, Mapping
from typing import Any

import can
import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

from drivers import attitude
from drivers.frames import (
    NO_FIX,
    Frame,
    GpsFrame,
    HeadingFrame,
    ImuFrame,
    MessageFrame,
    SolutionFrame,
    frame_to_dict,
)
from fusion.earth import E2 as _E2
from fusion.earth import A as _A
from fusion.earth import llh_to_ecef
from tools.capture import _kernels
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


def _pb_string(tag: int, s: str) -> bytes:
    """A proto3 string field (left out when empty)."""
    b = s.encode()
    return _pb_bytes(tag, b) if b else b""


def _bits(col: Any, n: int, width: int) -> np.ndarray:
    """float64 values as their little-endian bytes, ``(n, width, 8)``."""
    return np.ascontiguousarray(np.asarray(col, "<f8").reshape(n, width)).view(np.uint8).reshape(n, width, 8)


def _present(col: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """An optional column (None, a list with Nones, or an array; NaN is a value) as (set, values)."""
    if col is None:
        return np.zeros(n, np.bool_), np.zeros(n)
    if isinstance(col, np.ndarray):
        return np.ones(n, np.bool_), col
    has = np.array([v is not None for v in col], np.bool_)
    return has, np.array([0 if v is None else v for v in col])


def imu_payloads(t_ns: np.ndarray, device: str, kind: str, accel: Any, gyro: Any, temperature: Any = None,
                 status: Any = None, seq: Any = None, t_dev: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """``imu_message(...).SerializeToString()`` of many samples of one device and kind at once, the same
    bytes, without building the messages: (all the bytes, the end of each message). ``accel`` and
    ``gyro`` (n, 3); the optional fields an array (all set) or a sequence with Nones (tests hold the two
    together)."""
    n = len(t_ns)
    has_seq, seqs = _present(seq, n)
    seqs = seqs.astype(np.int64)
    stat = np.zeros(n, np.int64) if status is None else np.asarray(status, np.int64)
    if n and (stat.min() < 0 or stat.max() >= 1 << 32):
        raise ValueError("an IMU status outside uint32")
    has_temp, temp = _present(temperature, n)
    has_tdev, tdev = _present(t_dev, n)
    names = _name_fields(device, kind)
    out = np.empty(n * (len(names) + 120), np.uint8)
    ends = np.empty(n, np.int64)
    used = _kernels.imu_messages(np.asarray(t_ns, np.int64), names, _bits(accel, n, 3), _bits(gyro, n, 3),
                                 has_temp, _bits(temp, n, 1), stat, has_seq, seqs, has_tdev,
                                 _bits(tdev, n, 1), out, ends)
    return out[:used], ends


_names: dict[tuple[str, str], np.ndarray] = {}
_one = np.empty(256, np.uint8)


def _name_fields(device: str, kind: str) -> np.ndarray:
    names = _names.get((device, kind))
    if names is None:
        names = _names[(device, kind)] = np.frombuffer(_pb_string(0x12, device) + _pb_string(0x1A, kind),
                                                       np.uint8)
    return names


def imu_bytes(f: ImuFrame, t_ns: int) -> bytes:
    """``imu_message(f, t_ns).SerializeToString()``, the same bytes, the row ``imu_payloads`` writes."""
    status, seq, temp, t_dev = f.status, f.seq, f.temperature, f.t_dev
    if not 0 <= status < 1 << 32 or (seq is not None and not -(1 << 63) <= seq < 1 << 63):
        return imu_message(f, t_ns).SerializeToString()  # out of range: protobuf's own error
    names = _name_fields(f.device, f.kind)
    out = _one if len(names) < 128 else np.empty(len(names) + 128, np.uint8)
    (ax, ay, az), (gx, gy, gz) = f.accel, f.gyro
    n = _kernels.imu_message(out, t_ns, names, float(ax), float(ay), float(az), float(gx), float(gy),
                             float(gz), temp is not None, 0.0 if temp is None else float(temp), int(status),
                             seq is not None, 0 if seq is None else int(seq), t_dev is not None,
                             0.0 if t_dev is None else float(t_dev))
    return out[:n].tobytes()


def heading_bytes(f: HeadingFrame, t_ns: int) -> bytes:
    """``heading_message(f, t_ns).SerializeToString()``, the row ``heading_payloads`` writes."""
    names = _name_fields(f.device, f.kind)
    out = _one if len(names) < 128 else np.empty(len(names) + 128, np.uint8)
    dev, var = f.deviation, f.variation
    n = _kernels.heading_message(out, t_ns, names, float(f.heading), bool(f.true), dev is not None,
                                 0.0 if dev is None else float(dev), var is not None,
                                 0.0 if var is None else float(var))
    return out[:n].tobytes()


def heading_payloads(t_ns: np.ndarray, device: str, kind: str, heading: Any, true_north: Any = None,
                     deviation: Any = None, variation: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """``heading_message(...).SerializeToString()`` of many headings of one device and kind, as
    ``imu_payloads`` does for IMU samples."""
    n = len(t_ns)
    true = np.zeros(n, np.bool_) if true_north is None else np.asarray(true_north, np.bool_)
    has_dev, dev = _present(deviation, n)
    has_var, var = _present(variation, n)
    names = _name_fields(device, kind)
    out = np.empty(n * (len(names) + 60), np.uint8)
    ends = np.empty(n, np.int64)
    used = _kernels.heading_messages(np.asarray(t_ns, np.int64), names, _bits(heading, n, 1), true, has_dev,
                                     _bits(dev, n, 1), has_var, _bits(var, n, 1), out, ends)
    return out[:used], ends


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


def gps_payloads(t_ns: np.ndarray, device: str, lat: Any, lon: Any, mode: Any, height: Any = None,
                 hfom: Any = None, vfom: Any = None, vel_enu: Any = None, track: Any = None, sats: Any = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``gps_message(...).SerializeToString()`` of many fixes of one device at once, the same bytes,
    without building the messages: (all the bytes, the end of each message). ``lat``, ``lon`` (rad) and
    ``mode`` (its name) of each; the optional fields an array (all set), a sequence with Nones, or None
    (none set); ``vel_enu`` (n, 3) or a sequence of triples and Nones."""
    n = len(t_ns)
    has_vel, vel = np.zeros(n, np.bool_), np.zeros((n, 3))
    if isinstance(vel_enu, np.ndarray):
        has_vel[:], vel[:] = True, vel_enu
    elif vel_enu is not None:
        for j, v in enumerate(vel_enu):
            if v is not None:
                has_vel[j], vel[j] = True, v
    return _location_fixes(t_ns, device, lat, lon, mode, _present(height, n), _present(hfom, n),
                           _present(vfom, n), (has_vel, vel), _present(track, n), _present(sats, n))


GPS_COLUMNS = ("height", "hfom", "vfom", "vel_enu", "track", "sats")  # the optional fields a fix's bytes use


def gps_column_payloads(t_ns: np.ndarray, device: str, columns: Mapping[str, np.ndarray],
                        unset: Collection[str] = ()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A GPS frame group's columns (``drivers.batch.Group``: NaN stands for None in the columns of
    ``unset``, a column not there is None throughout) as ``writer.frame`` writes them: (the rows that
    are fixes, which go onto ``/gps/fix``, their ``gps_message`` bytes, the end of each). The other rows
    (no position, or a mode that is no fix) are logged as frames."""
    n = len(t_ns)

    def given(name: str) -> tuple[np.ndarray, np.ndarray]:
        col = columns.get(name)
        if col is None:
            return np.zeros(n, np.bool_), np.zeros((n, 3) if name == "vel_enu" else n)
        if name not in unset:
            return np.ones(n, np.bool_), col
        has = ~np.isnan(col) if col.ndim == 1 else ~np.isnan(col).any(axis=1)
        return has, np.where(has if col.ndim == 1 else has[:, None], col, 0)

    mode = np.asarray(columns["mode"], object)
    has_lat, _ = given("lat")
    has_lon, _ = given("lon")
    fix = has_lat & has_lon & ~np.isin(mode, list(NO_FIX))
    rows = np.flatnonzero(fix)
    opt = [given(name) for name in GPS_COLUMNS]
    opt = [(h[rows], v[rows]) for h, v in opt]
    blob, ends = _location_fixes(np.asarray(t_ns)[rows], device, columns["lat"][rows], columns["lon"][rows],
                                 mode[rows], *opt)
    return fix, blob, ends


def _location_fixes(t_ns: Any, device: str, lat: Any, lon: Any, mode: Any, height: tuple, hfom: tuple,
                    vfom: tuple, vel: tuple, track: tuple, sats: tuple) -> tuple[np.ndarray, np.ndarray]:
    """``gps_payloads`` with each optional field as (set, values)."""
    n = len(t_ns)
    values = np.zeros((n, 9))
    with np.errstate(over="ignore"):  # math.degrees of a huge angle is inf too
        values[:, 0] = np.degrees(np.asarray(lat, np.float64))  # math.degrees, the same double
        values[:, 1] = np.degrees(np.asarray(lon, np.float64))
    values[:, 2] = np.where(height[0], height[1], np.nan)
    hs = np.asarray(hfom[1], np.float64) / math.sqrt(2.0)
    vf = np.asarray(vfom[1], np.float64)
    has_cov = hfom[0] & vfom[0] & np.isfinite(hs) & np.isfinite(vf)
    if has_cov.any():  # squared as Python squares them (C pow, which differs from x * x in the last bit)
        values[has_cov, 3] = [x ** 2 for x in hs[has_cov].tolist()]
        values[has_cov, 4] = [x ** 2 for x in vf[has_cov].tolist()]
    has_track = np.asarray(track[0], np.bool_)
    values[:, 5] = np.where(has_track, track[1], 0.0)
    has_vel = np.asarray(vel[0], np.bool_)
    values[:, 6:9] = np.where(has_vel[:, None], vel[1], 0.0)
    sv = [int(x) if k else None for k, x in zip(np.asarray(sats[0]).tolist(), np.asarray(sats[1]).tolist(),
                                               strict=True)]
    meta, meta_ends = _metadata(np.asarray(mode, object).tolist(), sv)
    names = _frame_id(device)
    out = np.empty(n * (len(names) + 180) + len(meta), np.uint8)
    ends = np.empty(n, np.int64)
    bits = np.ascontiguousarray(values).view(np.uint8).reshape(n, 9, 8)
    used = _kernels.location_fixes(np.asarray(t_ns, np.int64), names, bits, has_cov, has_track, has_vel, meta,
                                   meta_ends, out, ends)
    return out[:used], ends


def _pb_bytes(tag: int, b: bytes) -> bytes:
    """A length-delimited field, present even when empty (a submessage)."""
    n, head = len(b), bytearray((tag,))
    while n >= 0x80:
        head.append((n & 0x7F) | 0x80)
        n >>= 7
    head.append(n)
    return bytes(head) + b


_meta_of: dict[tuple[str, int | None], bytes] = {}


def _metadata(modes: list[str], sats: list[int | None]) -> tuple[np.ndarray, np.ndarray]:
    """The ``metadata`` fields of ``gps_message`` (mode, and sats where given) of each row, as one
    array of bytes and the end of each row's."""
    parts = []
    for key in zip(modes, sats, strict=True):
        b = _meta_of.get(key)
        if b is None:
            mode, sv = key
            b = _pb_bytes(0x4A, _pb_string(0x0A, "mode") + _pb_string(0x12, mode))
            if sv is not None:
                b += _pb_bytes(0x4A, _pb_string(0x0A, "sats") + _pb_string(0x12, str(sv)))
            _meta_of[key] = b
        parts.append(b)
    ends = np.cumsum([len(b) for b in parts], dtype=np.int64) if parts else np.zeros(0, np.int64)
    return np.frombuffer(b"".join(parts), np.uint8), ends


_frame_ids: dict[str, np.ndarray] = {}


def _frame_id(device: str) -> np.ndarray:
    names = _frame_ids.get(device)
    if names is None:
        names = _frame_ids[device] = np.frombuffer(_pb_string(0x3A, device), np.uint8)
    return names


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
    msg = PoseInFrame(frame_id="enu")
    stamp(msg, t_ns)
    _vec(msg.pose.position, enu_position(s.lat, s.lon, s.height, origin))
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = attitude.quaternion(s.roll, s.pitch, s.heading)
    return msg


def enu_position(lat: float, lon: float, height: float, origin: tuple[float, float, float]
                 ) -> tuple[float, float, float]:
    """The ENU position (m) of a point around ``origin`` (lat, lon in rad, height in m): the numbers of
    ``fusion.earth.llh_to_enu``'s steps, the origin's part made once. Finite coordinates take
    ``fusion.earth.llh_to_ecef``'s operations on Python floats (math's sin, cos and sqrt are the ones
    numpy's give here, and tests hold the two bit for bit); others go through numpy itself."""
    ecef0, to_enu = _enu_frame(origin)
    if math.isfinite(lat) and math.isfinite(lon) and math.isfinite(height):
        s = math.sin(lat)
        rn = _A / math.sqrt(1.0 - _E2 * (s * s))
        cl = math.cos(lat)
        ecef = np.array(((rn + height) * cl * math.cos(lon), (rn + height) * cl * math.sin(lon),
                         (rn * (1.0 - _E2) + height) * s))
    else:
        ecef = np.asarray(llh_to_ecef(lat, lon, height), dtype=float)
    x, y, z = ((ecef - ecef0) @ to_enu).reshape(3).tolist()  # a 3-vector times the matrix, as numpy does it
    return x, y, z


def enu_positions(lat: np.ndarray, lon: np.ndarray, height: np.ndarray, origin: tuple[float, float, float]
                  ) -> np.ndarray:
    """``enu_position`` of many points, ``(n, 3)``, the same numbers: the ECEF positions in bulk (numpy's
    operations, element by element as for one), each offset into the frame as one vector (a product of
    many at once would sum in another order)."""
    ecef0, to_enu = _enu_frame(origin)
    with np.errstate(all="ignore"):
        d = np.asarray(llh_to_ecef(np.asarray(lat, np.float64), np.asarray(lon, np.float64),
                                   np.asarray(height, np.float64)), dtype=float).reshape(-1, 3) - ecef0
    out = np.empty_like(d)
    for i in range(len(d)):
        out[i] = d[i] @ to_enu
    return out


_fix_meta: dict[str, bytes] = {}


def solution_payloads(t_ns: np.ndarray, kind: str, child: str, lat: Any, lon: Any, height: Any, vel_enu: Any,
                      roll: Any, pitch: Any, heading: Any, origin: tuple[float, float, float],
                      aiding: Any = None, pos_std_enu: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """The fix, pose and transform of many solutions of one method at once (``solution_fix``,
    ``solution_pose`` and the ``FrameTransform`` that ``writer.transform`` makes of the pose, to the
    frame ``child``), the same bytes, without building the messages: (all the bytes, the end of each
    message, ``(n, 3)``: fix, pose, transform of each solution in turn). ``vel_enu`` ``(n, 3)``;
    ``aiding`` a sequence of names (None: ``none`` throughout); ``pos_std_enu`` None, or ``(n, 3)``
    with NaN for a value the solution lacks (no covariance then, as ``solution_fix``)."""
    n = len(t_ns)
    lat = np.asarray(lat, np.float64)
    lon = np.asarray(lon, np.float64)
    values = np.zeros((n, _kernels.SOL_VALUES))
    with np.errstate(over="ignore"):
        values[:, _kernels.SOL_LAT_DEG] = np.degrees(lat)  # math.degrees, the same double
        values[:, _kernels.SOL_LON_DEG] = np.degrees(lon)
    values[:, _kernels.SOL_HEIGHT] = height
    has_cov = np.zeros(n, np.bool_)
    if pos_std_enu is not None:
        std = np.asarray(pos_std_enu, np.float64).reshape(n, 3)
        has_cov = np.isfinite(std).all(axis=1)
        if has_cov.any():  # squared as Python squares them (C pow)
            values[has_cov, _kernels.SOL_COV_E:_kernels.SOL_COV_U + 1] = [
                [x ** 2 for x in row] for row in std[has_cov].tolist()]
    values[:, _kernels.SOL_HEADING] = heading
    values[:, _kernels.SOL_VEL:_kernels.SOL_VEL + 3] = np.asarray(vel_enu, np.float64).reshape(n, 3)
    values[:, _kernels.SOL_POS:_kernels.SOL_POS + 3] = enu_positions(lat, lon, height, origin)
    quaternion = attitude.quaternion
    values[:, _kernels.SOL_QUAT:_kernels.SOL_QUAT + 4] = [
        quaternion(r, p, h) for r, p, h in zip(np.asarray(roll, np.float64).tolist(),
                                                np.asarray(pitch, np.float64).tolist(),
                                                np.asarray(heading, np.float64).tolist(), strict=True)]
    parts = []
    for name in (["none"] * n if aiding is None else aiding):
        b = _fix_meta.get(name)
        if b is None:
            b = _fix_meta[name] = _pb_bytes(0x4A, _pb_string(0x0A, "aiding") + _pb_string(0x12, name))
        parts.append(b)
    meta_ends = np.cumsum([len(b) for b in parts], dtype=np.int64) if parts else np.zeros(0, np.int64)
    meta = np.frombuffer(b"".join(parts), np.uint8)
    fix_names = np.frombuffer(_pb_string(0x3A, kind), np.uint8)
    child_names = np.frombuffer(_pb_string(0x1A, child), np.uint8)
    out = np.empty(n * (len(fix_names) + len(child_names) + 400) + len(meta), np.uint8)
    ends = np.empty((n, 3), np.int64)
    bits = np.ascontiguousarray(values).view(np.uint8).reshape(n, _kernels.SOL_VALUES, 8)
    used = _kernels.solutions(np.asarray(t_ns, np.int64), fix_names, meta, meta_ends, bits, has_cov,
                              child_names, out, ends)
    return out[:used], ends


_enu_frames: dict[tuple[float, float, float], tuple[np.ndarray, np.ndarray]] = {}


def _enu_frame(origin: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The ECEF position of an ENU frame's origin and the matrix that takes ECEF offsets into it
    (``fusion.earth.ecef_to_enu``'s, from the same calls)."""
    frame = _enu_frames.get(origin)
    if frame is None:
        from fusion.earth import ecef_to_enu_matrix

        lat0, lon0, h0 = origin
        frame = _enu_frames[origin] = (llh_to_ecef(lat0, lon0, h0), ecef_to_enu_matrix(lat0, lon0).T)
    return frame


class _NotPlain(Exception):
    """A value that ``message_json`` leaves to ``frame_to_dict`` and ``json.dumps``."""


_json_string = json.encoder.encode_basestring_ascii  # json.dumps' own, ensure_ascii as there


def _json_value(v: Any) -> str:
    """A str, int, float, bool or None as ``json.dumps`` writes it after ``frame_to_dict`` (NaN as
    null); anything else raises ``_NotPlain``."""
    t = type(v)
    if t is float:
        if v != v:
            return "null"
        if v in (math.inf, -math.inf):
            return "Infinity" if v > 0 else "-Infinity"
        return float.__repr__(v)
    if t is str:
        return _json_string(v)
    if v is None:
        return "null"
    if t is bool:
        return "true" if v else "false"
    if t is int:
        return int.__repr__(v)
    raise _NotPlain


_message_heads: dict[tuple[str, str], str] = {}


def frame_json(frame: Frame) -> bytes:
    """``json.dumps(frame_to_dict(frame)).encode()``, the same bytes: a ``MessageFrame`` whose fields
    are plain values (str keys; str, int, float, bool or None values) written straight from its fields,
    without the dict and the encoder's walk; any other frame through them."""
    if type(frame) is MessageFrame:
        try:
            head = _message_heads.get((frame.device, frame.kind))
            if head is None:
                if type(frame.device) is not str or type(frame.kind) is not str:
                    raise _NotPlain
                head = _message_heads[(frame.device, frame.kind)] = (
                    f'{{"type": "MessageFrame", "device": {_json_string(frame.device)}, '
                    f'"kind": {_json_string(frame.kind)}, "t": ')
            fields = []
            for k, v in frame.fields.items():
                if type(k) is not str:
                    raise _NotPlain
                fields.append(f"{_json_string(k)}: {_json_value(v)}")
            return f'{head}{_json_value(frame.t)}, "fields": {{{", ".join(fields)}}}}}'.encode()
        except _NotPlain:
            pass
    return json.dumps(frame_to_dict(frame)).encode()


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


def can_message_or_none(t: float, data: bytes) -> can.Message | None:
    """``can_message``, or None for text that is no CAN frame (not ASCII, an id or data that are not
    hex, an id beyond 29 bits): a ``/can/raw`` message a damaged or foreign writer left, which the reader
    counts and keeps rather than failing on."""
    try:
        msg = can_message(t, data)
    except ValueError:
        return None
    return msg if 0 <= msg.arbitration_id <= 0x1FFFFFFF else None
