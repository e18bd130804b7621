"""Captures: MCAP files laid out as DESIGN.md says, written and read back.

Per device one raw channel ``/{device}/raw`` with every byte read (message = the bytes of one read,
``log_time`` = arrival of its first byte), the decoded channels beside it (``/imu``, ``/gps/fix``,
``/compass/heading``, ``/{device}/messages``), solutions (``/nav/*``, simulation truth ``/truth/*``),
``/diagnostics`` and a metadata record ``navhil``.

Times in this API are seconds on the capture's clock, the clock of the frames' ``t``; MCAP log times are
``origin_ns + round(t * 1e9)`` and ``origin_ns`` is kept in the metadata, so reading gives back the same
``t``. A capture is written to ``<path>.part`` and renamed to ``path`` only when it is complete, so a file
under its final name is always whole; an interrupted one keeps everything up to its last ``flush`` and
``recover`` completes it.
"""

from __future__ import annotations

import heapq
import json
import math
import os
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import can
import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf.message import DecodeError
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from drivers import registry
from drivers.frames import (
    NO_FIX,
    SOLUTION_DTYPE,
    Frame,
    GpsFrame,
    HeadingFrame,
    ImuFrame,
    SolutionFrame,
    frame_to_dict,
)
from drivers.j1939 import Decoder as J1939Decoder
from tools import __version__
from tools.atomic import part_path, replacing
from tools.errors import UserError
from tools.schemas import Heading, Imu, file_descriptor_set

RAW_ENCODING = "application/octet-stream"  # schema-less bytes, exactly as the port delivered them
CAN_DEVICE = "can"
LOG_LEVELS = {"debug": Log.DEBUG, "info": Log.INFO, "warning": Log.WARNING, "error": Log.ERROR}
MAGIC = b"\x89MCAP0\r\n"


class CaptureError(UserError):
    """A capture that cannot be read or written as asked."""


def raw_topic(device: str) -> str:
    return f"/{device}/raw"


def _stamp(msg: Any, t_ns: int) -> None:
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(t_ns, 1_000_000_000)


class CaptureWriter:
    """Write one capture. ``metadata`` values may be any JSON-able value (stored as JSON text);
    ``origin_ns`` is the POSIX time (ns) of ``t = 0`` on the capture clock."""

    def __init__(self, path: str | Path, metadata: Mapping[str, Any] | None = None, origin_ns: int = 0,
                 chunk_size: int = 1 << 20) -> None:
        self.path = Path(path)
        self.part = part_path(self.path)
        self.origin_ns = int(origin_ns)
        try:
            self._file: IO[bytes] = open(self.part, "wb")  # closed by close/discard/abandon
        except OSError as e:
            raise CaptureError(f"cannot write {self.part}: {e.strerror}") from None
        self._mcap = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._mcap.start(library=f"navhil/{__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._origin_llh: tuple[float, float, float] | None = None
        self.closed = False
        meta = {"software": f"navhil {__version__}", **(metadata or {}), "origin_ns": self.origin_ns}
        self.add_metadata("navhil", {k: json.dumps(v) for k, v in meta.items()})

    # --- low level -------------------------------------------------------------------------------
    def _schema(self, descriptor: Any) -> int:
        name = descriptor.full_name
        if name not in self._schemas:
            self._schemas[name] = self._mcap.register_schema(name, "protobuf",
                                                              file_descriptor_set(descriptor))
        return self._schemas[name]

    def _channel(self, topic: str, encoding: str, schema_id: int = 0,
                 metadata: Mapping[str, str] | None = None) -> int:
        if topic not in self._channels:
            self._channels[topic] = self._mcap.register_channel(topic, encoding, schema_id,
                                                                 dict(metadata or {}))
        return self._channels[topic]

    def _ns(self, t: float | None) -> int:
        if t is None or not math.isfinite(t):
            raise CaptureError("a message without a time cannot go into a capture")
        return max(0, self.origin_ns + round(t * 1e9))

    def _add(self, channel: int, t_ns: int, data: bytes, publish_ns: int | None = None) -> None:
        seq = self._seq.get(channel, 0)
        self._seq[channel] = seq + 1
        try:
            self._mcap.add_message(channel, log_time=t_ns, data=data,
                                   publish_time=t_ns if publish_ns is None else publish_ns, sequence=seq)
        except OSError as e:
            raise CaptureError(f"writing {self.part} failed: {e.strerror}") from None

    def _proto(self, topic: str, msg: Any, t_ns: int, metadata: Mapping[str, str] | None = None) -> None:
        channel = self._channel(topic, "protobuf", self._schema(msg.DESCRIPTOR), metadata)
        self._add(channel, t_ns, msg.SerializeToString())

    # --- what producers call -----------------------------------------------------------------
    def raw(self, device: str, t: float, data: bytes, t_read: float | None = None) -> None:
        """Bytes of one read from ``device``'s port; ``t`` = arrival of the first byte, ``t_read`` = when
        the read returned them, kept as the message's publish time (at least 1 ns after its log time,
        so that a capture without delivery times, publish time = log time, is told apart)."""
        t_ns = self._ns(t)
        publish_ns = None if t_read is None else max(self._ns(t_read), t_ns + 1)
        self._add(self._channel(raw_topic(device), RAW_ENCODING, metadata={"device": device}),
                  t_ns, bytes(data), publish_ns)

    def can(self, t: float, msg: can.Message) -> None:
        """One CAN frame, stored as its candump text (``18F02A80#0011...``), replayable and readable."""
        ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
        body = "R" if msg.is_remote_frame else msg.data.hex().upper()
        self._add(self._channel(raw_topic(CAN_DEVICE), RAW_ENCODING, metadata={"device": CAN_DEVICE}),
                  self._ns(t), f"{ident}#{body}".encode())

    def frame(self, frame: Frame) -> None:
        """A decoded frame onto its channel (DESIGN.md's table)."""
        t_ns = self._ns(frame.t)
        if isinstance(frame, ImuFrame):
            self._proto("/imu", _imu_message(frame, t_ns), t_ns)
        elif isinstance(frame, HeadingFrame):
            self._proto("/compass/heading", _heading_message(frame, t_ns), t_ns)
        elif (isinstance(frame, GpsFrame) and frame.lat is not None and frame.lon is not None
              and frame.mode not in NO_FIX):
            self._proto("/gps/fix", _gps_message(frame, t_ns), t_ns)
        elif isinstance(frame, SolutionFrame):
            self.solution(frame)
        else:  # no-fix epochs, replies, status: logged as they came, in JSON
            channel = self._channel(f"/{frame.device.split(':')[0]}/messages", "json",
                                    self._json_schema())
            self._add(channel, t_ns, json.dumps(frame_to_dict(frame)).encode())

    def frames(self, frames: Iterable[Frame]) -> None:
        for f in frames:
            self.frame(f)

    def solution(self, s: SolutionFrame) -> None:
        """``/truth/fix`` + ``/truth/pose`` for simulation truth, ``/nav/fix`` + ``/nav/pose`` otherwise.
        The pose is in a local ENU frame whose origin (the first solution) is in the channel metadata."""
        prefix = "/truth" if s.device == "truth" else "/nav"
        t_ns = self._ns(s.t)
        if self._origin_llh is None:
            self._origin_llh = (s.lat, s.lon, s.height)
        self._proto(f"{prefix}/fix", _solution_fix(s, t_ns), t_ns, {"method": s.kind})
        lat0, lon0, h0 = self._origin_llh
        origin = {"frame": "enu", "lat0_deg": repr(math.degrees(lat0)), "lon0_deg": repr(math.degrees(lon0)),
                  "h0_m": repr(h0)}
        self._proto(f"{prefix}/pose", _solution_pose(s, t_ns, self._origin_llh), t_ns, origin)

    def transform(self, s: SolutionFrame) -> None:
        """``/truth/tf`` or ``/nav/tf``: a ``foxglove.FrameTransform`` from ``enu`` (origin: the first
        solution, as for the poses) to the body frame ``truth`` / ``nav``, for the 3-D panel."""
        prefix = "truth" if s.device == "truth" else "nav"
        t_ns = self._ns(s.t)
        if self._origin_llh is None:
            self._origin_llh = (s.lat, s.lon, s.height)
        pose = _solution_pose(s, t_ns, self._origin_llh).pose
        msg = FrameTransform(parent_frame_id="enu", child_frame_id=prefix)
        _stamp(msg, t_ns)
        msg.translation.CopyFrom(pose.position)
        msg.rotation.CopyFrom(pose.orientation)
        self._proto(f"/{prefix}/tf", msg, t_ns, {"method": s.kind})

    def log(self, t: float, level: str, text: str, name: str = "navhil") -> None:
        """One line of ``/diagnostics`` (``level``: debug, info, warning, error)."""
        t_ns = self._ns(t)
        msg = Log(level=LOG_LEVELS[level], message=text, name=name)
        _stamp(msg, t_ns)
        self._proto("/diagnostics", msg, t_ns)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._mcap.add_metadata(name, dict(data))

    def flush(self) -> None:
        """Everything written so far is on disk, readable by ``recover`` after a crash."""
        try:
            self._mcap.flush()
            os.fsync(self._file.fileno())
        except OSError as e:
            raise CaptureError(f"writing {self.part} failed: {e.strerror}") from None

    def close(self) -> Path:
        """Finish the file (summary, indexes) and give it its final name."""
        if not self.closed:
            try:
                self._mcap.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            except OSError as e:
                self._file.close()
                self.closed = True
                raise CaptureError(f"finishing {self.part} failed: {e.strerror}") from None
            self._file.close()
            self.closed = True
            os.replace(self.part, self.path)
        return self.path

    def discard(self) -> None:
        """Drop an unfinished capture (a conversion that failed): nothing is left behind."""
        if not self._file.closed:
            self._file.close()
        self.closed = True
        self.part.unlink(missing_ok=True)

    def abandon(self) -> None:
        """Stop writing after an error, keeping the ``.part`` file for ``recover``."""
        if not self._file.closed:
            try:
                self._file.flush()
            except OSError:
                pass
            self._file.close()
        self.closed = True

    _json_schema_id: int | None = None

    def _json_schema(self) -> int:
        if self._json_schema_id is None:
            schema = {"type": "object", "title": "navhil frame", "properties": {"type": {"type": "string"}}}
            self._json_schema_id = self._mcap.register_schema("navhil.Frame", "jsonschema",
                                                              json.dumps(schema).encode())
        return self._json_schema_id

    def __enter__(self) -> CaptureWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abandon()


# --- frame <-> message -----------------------------------------------------------------------------
def _vec(target: Any, v: Iterable[float]) -> None:
    target.x, target.y, target.z = v


def _imu_message(f: ImuFrame, t_ns: int) -> Imu:
    msg = Imu(device=f.device, kind=f.kind, status=f.status)
    _stamp(msg, t_ns)
    _vec(msg.accel, f.accel)
    _vec(msg.gyro, f.gyro)
    if f.temperature is not None:
        msg.temperature = f.temperature
    if f.seq is not None:
        msg.seq = f.seq
    if f.t_dev is not None:
        msg.t_dev = f.t_dev
    return msg


def _heading_message(f: HeadingFrame, t_ns: int) -> Heading:
    msg = Heading(device=f.device, kind=f.kind, heading=f.heading, true_north=f.true)
    _stamp(msg, t_ns)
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


def _gps_message(f: GpsFrame, t_ns: int) -> LocationFix:
    msg = LocationFix(frame_id=f.device, latitude=math.degrees(f.lat), longitude=math.degrees(f.lon),
                      altitude=f.height if f.height is not None else math.nan)
    _stamp(msg, t_ns)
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


def _solution_fix(s: SolutionFrame, t_ns: int) -> LocationFix:
    msg = LocationFix(frame_id=s.kind, latitude=math.degrees(s.lat), longitude=math.degrees(s.lon),
                      altitude=s.height, heading=s.heading)
    _stamp(msg, t_ns)
    _vec(msg.velocity, s.vel_enu)
    if s.pos_std_enu is not None:
        _covariance(msg, s.pos_std_enu)
    msg.metadata.add(key="aiding", value=s.aiding)
    return msg


def _quaternion(roll: float, pitch: float, heading: float) -> tuple[float, float, float, float]:
    """C_b^n of the body (x fwd, y left, z up) in ENU as (x, y, z, w): Rz(yaw) Ry(-pitch) Rx(roll)
    with yaw = pi/2 - heading (firmware_sim.trajectory's convention)."""
    yaw = 0.5 * math.pi - heading
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(-pitch / 2), math.sin(-pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def _attitude(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """(roll, pitch, heading) back from ``_quaternion``'s output."""
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = -math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, (0.5 * math.pi - yaw) % (2 * math.pi)


def _solution_pose(s: SolutionFrame, t_ns: int, origin: tuple[float, float, float]) -> PoseInFrame:
    from fusion.earth import llh_to_enu  # the one LLH -> ENU in the project

    msg = PoseInFrame(frame_id="enu")
    _stamp(msg, t_ns)
    _vec(msg.pose.position, np.asarray(llh_to_enu(s.lat, s.lon, s.height, *origin)).reshape(3))
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = _quaternion(s.roll, s.pitch, s.heading)
    return msg


# --- reading ---------------------------------------------------------------------------------------
class Capture:
    """Read a capture. A truncated file (no summary) is read up to where it ends; ``complete`` says
    which it was."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._file: IO[bytes] = open(self.path, "rb")  # closed by close()
        except OSError as e:
            raise CaptureError(f"cannot read {self.path}: {e.strerror}") from None
        if self._file.read(len(MAGIC)) != MAGIC:
            self._file.close()
            raise CaptureError(f"{self.path} is not an MCAP file")
        self._file.seek(0)
        try:
            self._reader = make_reader(self._file, validate_crcs=True)
            self._summary = self._reader.get_summary()
            self._metadata = {m.name: m.metadata for m in self._reader.iter_metadata()}
        except Exception:  # no footer/summary (the writer was stopped): read it record by record
            self._summary = None
        self.complete = self._summary is not None
        if not self.complete:
            self._metadata = {m.name: m.metadata for m in _records(self.path) if _is(m, "Metadata")}
        raw = self._metadata.get("navhil")
        if raw is None:
            self._file.close()
            raise CaptureError(f"{self.path} has no navhil metadata: not a navhil capture")
        self.metadata: dict[str, Any] = {k: _json_or_text(v) for k, v in raw.items()}
        self.origin_ns = int(self.metadata.get("origin_ns", 0))
        self.devices: dict[str, dict[str, Any]] = dict(self.metadata.get("devices", {}))

    def _messages(self, topics: list[str]) -> Iterator[tuple[Any, Any]]:
        """(channel, message) in log-time order; a truncated file is read in file order up to its end."""
        if self.complete:
            for _, channel, message in self._reader.iter_messages(topics=topics, log_time_order=True):
                yield channel, message
            return
        channels: dict[int, Any] = {}
        found = []
        for rec in _records(self.path):
            if _is(rec, "Channel"):
                channels[rec.id] = rec
            elif (_is(rec, "Message") and rec.channel_id in channels
                  and channels[rec.channel_id].topic in topics):
                found.append((rec.log_time, rec.sequence, channels[rec.channel_id], rec))
        found.sort(key=lambda r: (r[0], r[1]))
        for _, _, channel, rec in found:
            yield channel, rec

    def t(self, log_time: int) -> float:
        return (log_time - self.origin_ns) / 1e9

    def topics(self) -> dict[str, tuple[str, int]]:
        """{topic: (schema name, message count)} ('' for the raw channels)."""
        if self.complete and self._summary.statistics is not None:
            counts = self._summary.statistics.channel_message_counts
            out = {}
            for cid, ch in self._summary.channels.items():
                schema = self._summary.schemas.get(ch.schema_id)
                out[ch.topic] = (schema.name if schema else "", counts.get(cid, 0))
            return out
        out: dict[str, tuple[str, int]] = {}
        schemas: dict[int, str] = {}
        channels: dict[int, Any] = {}
        for rec in _records(self.path):
            if _is(rec, "Schema"):
                schemas[rec.id] = rec.name
            elif _is(rec, "Channel"):
                channels[rec.id] = rec
                out.setdefault(rec.topic, (schemas.get(rec.schema_id, ""), 0))
            elif _is(rec, "Message") and rec.channel_id in channels:
                name, n = out[channels[rec.channel_id].topic]
                out[channels[rec.channel_id].topic] = (name, n + 1)
        return out

    def times(self, topics: Iterable[str] | None = None) -> dict[str, np.ndarray]:
        """Log times (s, capture clock, ascending) of the messages of each topic, read without
        decoding them: rates and gaps."""
        names = list(self.topics()) if topics is None else list(topics)
        out: dict[str, list[int]] = {t: [] for t in names}
        for channel, m in self._messages(names):
            out[channel.topic].append(m.log_time)
        return {t: (np.asarray(v, dtype=np.int64) - self.origin_ns) / 1e9 for t, v in out.items()}

    def raw(self, device: str) -> Iterator[tuple[float, bytes]]:
        """The bytes of each read from ``device``, with the arrival time of its first byte."""
        for _, m in self._messages([raw_topic(device)]):
            yield self.t(m.log_time), m.data

    def reads(self, device: str) -> Iterator[tuple[float, float | None, bytes]]:
        """Each read from ``device`` as (arrival of its first byte, when the read returned it or None
        where the capture does not say, bytes)."""
        for _, m in self._messages([raw_topic(device)]):
            t_read = self.t(m.publish_time) if m.publish_time != m.log_time else None
            yield self.t(m.log_time), t_read, m.data

    def raw_devices(self) -> list[str]:
        return sorted(t.split("/")[1] for t in self.topics() if t.endswith("/raw"))

    def frames(self, devices: Iterable[str] | None = None) -> Iterator[Frame]:
        """Frames decoded afresh from the raw channels by the drivers (at each port's recorded baud),
        merged in time order: the one way a capture is read for processing."""
        names = list(devices) if devices is not None else self.raw_devices()
        return heapq.merge(*(self._decode(d) for d in names), key=_frame_time)

    def decoder_stats(self, device: str) -> dict[str, Any]:
        """Decode ``device``'s raw channel and return its decoder's statistics."""
        dec, frames = self._decoding(device)
        for _ in frames:
            pass
        return dec.stats.as_dict()

    def _decode(self, device: str) -> Iterator[Frame]:
        try:
            _, frames = self._decoding(device)
        except registry.UnknownDevice:
            return  # a raw channel of a device this version does not speak: kept, not decoded
        yield from frames

    def _decoding(self, device: str) -> tuple[Any, Iterator[Frame]]:
        """``device``'s decoder (at the recorded baud) and, lazily, the frames it gives from the raw
        channel."""
        if device == CAN_DEVICE:
            j1939 = J1939Decoder()
            return j1939, (f for t, data in self.raw(device)
                           for f in j1939.feed_message(can_message(t, data)))
        dec = registry.get(device).decoder(self.devices.get(device, {}).get("baud"))

        def frames() -> Iterator[Frame]:
            for t, t_read, data in self.reads(device):
                yield from dec.feed(data, t, t_read)
            yield from dec.finish()

        return dec, frames()

    def solutions(self, kind: str = "truth") -> np.ndarray:
        """``/truth/*`` (``kind="truth"``) or ``/nav/*`` (any other) as a ``SOLUTION_DTYPE`` array."""
        prefix = "/truth" if kind == "truth" else "/nav"
        fixes, poses = {}, {}
        for channel, m in self._messages([f"{prefix}/fix", f"{prefix}/pose"]):
            (fixes if channel.topic.endswith("/fix") else poses)[m.log_time] = m.data
        out = np.zeros(len(fixes), SOLUTION_DTYPE)
        for i, (log_time, data) in enumerate(sorted(fixes.items())):
            fix = LocationFix.FromString(data)
            roll = pitch = math.nan
            if log_time in poses:
                q = PoseInFrame.FromString(poses[log_time]).pose.orientation
                roll, pitch, _ = _attitude(q.x, q.y, q.z, q.w)
            cov = list(fix.position_covariance)
            std = [math.sqrt(cov[k]) for k in (0, 4, 8)] if len(cov) == 9 else [math.nan] * 3
            out[i] = (self.t(log_time), math.radians(fix.latitude), math.radians(fix.longitude),
                      fix.altitude, (fix.velocity.x, fix.velocity.y, fix.velocity.z), roll, pitch,
                      fix.heading, std)
        return out

    def decoded(self, topic: str) -> Iterator[tuple[float, Any]]:
        """(t, protobuf message or JSON dict) of a decoded channel, for inspection and export."""
        classes = {"navhil.Imu": Imu, "navhil.Heading": Heading, "foxglove.LocationFix": LocationFix,
                   "foxglove.PoseInFrame": PoseInFrame, "foxglove.Log": Log,
                   "foxglove.FrameTransform": FrameTransform}
        schema = self.topics().get(topic, ("", 0))[0]
        for _, m in self._messages([topic]):
            try:
                if schema in classes:
                    yield self.t(m.log_time), classes[schema].FromString(m.data)
                elif schema == "navhil.Frame":
                    yield self.t(m.log_time), json.loads(m.data)
                else:
                    yield self.t(m.log_time), m.data
            except (DecodeError, ValueError) as e:
                raise CaptureError(f"{self.path}: a message on {topic} does not decode ({e})") from None

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> Capture:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _frame_time(f: Frame) -> float:
    return f.t if f.t is not None else -math.inf


def _json_or_text(v: str) -> Any:
    try:
        return json.loads(v)
    except ValueError:
        return v


def can_message(t: float, data: bytes) -> can.Message:
    ident, _, body = data.decode("ascii").partition("#")
    remote = body == "R"
    return can.Message(timestamp=t, arbitration_id=int(ident, 16), is_extended_id=len(ident) > 3,
                       is_remote_frame=remote, data=b"" if remote else bytes.fromhex(body))


def _is(record: Any, name: str) -> bool:
    return type(record).__name__ == name


def _records(path: Path) -> Iterator[Any]:
    """Every record of an MCAP file in file order, chunks opened, up to where a truncated file ends."""
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=False, validate_crcs=True)
        try:
            yield from reader.records
        except Exception:  # the file ends or breaks here: whatever the reader says, stop
            return


def recover(src: str | Path, dst: str | Path) -> dict[str, int]:
    """Rewrite an interrupted capture (``.part``, or any MCAP without its summary) as a complete one;
    returns {topic: messages kept}."""
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise CaptureError("recover writes a new file: give an output path other than the input")
    channels: dict[int, Any] = {}
    kept: dict[str, int] = {}
    try:
        with replacing(dst) as out, open(out, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(library=f"navhil/{__version__} recover")
            ids: dict[int, int] = {}
            sids: dict[int, int] = {}
            seen_any = False
            for rec in _records(src):
                seen_any = True
                if _is(rec, "Schema"):
                    sids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif _is(rec, "Channel"):
                    channels[rec.id] = rec
                    ids[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                     sids.get(rec.schema_id, 0), dict(rec.metadata))
                elif _is(rec, "Message") and rec.channel_id in ids:
                    w.add_message(ids[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    topic = channels[rec.channel_id].topic
                    kept[topic] = kept.get(topic, 0) + 1
                elif _is(rec, "Metadata"):
                    w.add_metadata(rec.name, dict(rec.metadata))
            if not seen_any:
                raise CaptureError(f"{src} holds no MCAP records: nothing to recover")
            w.finish()
    except OSError as e:
        raise CaptureError(f"cannot recover {src} into {dst}: {e.strerror}") from None
    return kept
