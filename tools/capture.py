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
import sys
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import can
import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf.message import DecodeError
from mcap.data_stream import RecordBuilder
from mcap.records import Channel as McapChannel
from mcap.records import Schema as McapSchema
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
from tools.atomic import check_output, commit, lock, part_path, replacing, temporary
from tools.errors import UserError
from tools.mcap_scan import MAGIC, Damage, McapFile, Message, Metadata, Schema, walk
from tools.schemas import Heading, Imu, file_descriptor_set

RAW_ENCODING = "application/octet-stream"  # schema-less bytes, exactly as the port delivered them
CAN_DEVICE = "can"
LOG_LEVELS = {"debug": Log.DEBUG, "info": Log.INFO, "warning": Log.WARNING, "error": Log.ERROR}


class CaptureError(UserError):
    """A capture that cannot be read or written as asked."""


def raw_topic(device: str) -> str:
    return f"/{device}/raw"


def _stamp(msg: Any, t_ns: int) -> None:
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(t_ns, 1_000_000_000)


CHUNK_SECONDS = 1.0  # of log time in one chunk at most: what one damaged chunk costs


class _Out:
    """An ``mcap`` writer whose chunks hold about ``CHUNK_SECONDS`` of log time, and whose schema and
    channel records are also written once outside any chunk: a chunk lost to damage then never hides
    what the messages of later chunks are."""

    def __init__(self, file: IO[bytes], library: str, chunk_size: int = 1 << 20) -> None:
        self.file = file
        self.mcap = Writer(file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self.mcap.start(library=library)
        self._t0 = self._t1 = 0
        self._empty = True  # no message in the chunk being built

    def _outside(self, record: Any) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self.file.write(builder.end())

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        self.flush()
        sid = self.mcap.register_schema(name, encoding, data)
        self._outside(McapSchema(id=sid, name=name, encoding=encoding, data=data))
        return sid

    def channel(self, topic: str, encoding: str, schema_id: int, metadata: Mapping[str, str]) -> int:
        self.flush()
        cid = self.mcap.register_channel(topic, encoding, schema_id, dict(metadata))
        self._outside(McapChannel(id=cid, topic=topic, message_encoding=encoding, schema_id=schema_id,
                                  metadata=dict(metadata)))
        return cid

    def message(self, channel: int, log_time: int, publish_time: int, data: bytes, sequence: int) -> None:
        if self._empty:
            self._t0 = self._t1 = log_time
            self._empty = False
        else:
            lo, hi = min(self._t0, log_time), max(self._t1, log_time)
            if hi - lo > CHUNK_SECONDS * 1e9:
                self.flush()
                lo = hi = log_time
                self._empty = False
            self._t0, self._t1 = lo, hi
        self.mcap.add_message(channel, log_time=log_time, data=data, publish_time=publish_time,
                              sequence=sequence)

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        self.mcap.add_metadata(name, dict(data))

    def flush(self) -> None:
        """End the chunk being built and hand everything to the file."""
        self.mcap.flush()
        self._empty = True

    def finish(self) -> None:
        self.mcap.finish()
        self.file.flush()


class CaptureWriter:
    """Write one capture. ``metadata`` values may be any JSON-able value (stored as JSON text);
    ``origin_ns`` is the POSIX time (ns) of ``t = 0`` on the capture clock.

    A batch writer (the default) writes a temporary file of its own next to ``path`` and renames it at
    ``close``, after checking that ``path`` is none of ``inputs``; ``discard`` (or an exception inside
    ``with``) removes it. ``recoverable=True`` is the logger's: it writes ``path.part`` (made new, never
    an existing file) under an exclusive lock, keeps it when stopped by an error (``abandon``) for
    ``navhil recover``, and flushes the header and metadata at once, so even a writer killed in its
    first second leaves a valid capture."""

    def __init__(self, path: str | Path, metadata: Mapping[str, Any] | None = None, origin_ns: int = 0,
                 chunk_size: int = 1 << 20, recoverable: bool = False,
                 inputs: Iterable[str | Path] = ()) -> None:
        self.path = Path(path)
        self.recoverable = recoverable
        self.inputs = list(inputs)
        self.origin_ns = int(origin_ns)
        self.closed = False
        self.part = part_path(self.path) if recoverable else temporary(self.path)
        try:
            if recoverable:
                fd = os.open(self.part, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
                try:
                    lock(fd, self.part)
                except BaseException:
                    os.close(fd)
                    os.unlink(self.part)
                    raise
                self._file: IO[bytes] = os.fdopen(fd, "wb")  # closed by close/discard/abandon
            else:
                self._file = open(self.part, "wb")
        except FileExistsError:
            raise CaptureError(f"{self.part} exists: complete it (navhil recover) or remove it") from None
        except OSError as e:
            self.part.unlink(missing_ok=True)
            raise CaptureError(f"cannot write {self.part}: {e.strerror}") from None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._origin_llh: tuple[float, float, float] | None = None
        self._json_schema_id: int | None = None
        meta = {"software": f"navhil {__version__}", **(metadata or {}), "origin_ns": self.origin_ns}
        try:
            self._out = _Out(self._file, f"navhil/{__version__}", chunk_size)
            self._out.metadata("navhil", {k: json.dumps(v) for k, v in meta.items()})
            self._out.flush()
            if recoverable:
                os.fsync(self._file.fileno())
        except OSError as e:
            self.discard()
            raise CaptureError(f"cannot write {self.part}: {e.strerror}") from None

    # --- low level -------------------------------------------------------------------------------
    def _failed(self, e: OSError) -> CaptureError:
        return CaptureError(f"writing {self.part} failed: {e.strerror}")

    def _schema(self, descriptor: Any) -> int:
        name = descriptor.full_name
        if name not in self._schemas:
            try:
                self._schemas[name] = self._out.schema(name, "protobuf", file_descriptor_set(descriptor))
            except OSError as e:
                raise self._failed(e) from None
        return self._schemas[name]

    def _channel(self, topic: str, encoding: str, schema_id: int = 0,
                 metadata: Mapping[str, str] | None = None) -> int:
        if topic not in self._channels:
            try:
                self._channels[topic] = self._out.channel(topic, encoding, schema_id, metadata or {})
            except OSError as e:
                raise self._failed(e) from None
        return self._channels[topic]

    def _ns(self, t: float | None) -> int:
        if t is None or not math.isfinite(t):
            raise CaptureError("a message without a time cannot go into a capture")
        return max(0, self.origin_ns + round(t * 1e9))

    def _add(self, channel: int, t_ns: int, data: bytes, publish_ns: int | None = None) -> None:
        seq = self._seq.get(channel, 0)
        self._seq[channel] = seq + 1
        try:
            self._out.message(channel, t_ns, t_ns if publish_ns is None else publish_ns, data, seq)
        except OSError as e:
            raise self._failed(e) from None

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
        try:
            self._out.metadata(name, data)
        except OSError as e:
            raise self._failed(e) from None

    def flush(self) -> None:
        """Everything written so far is on disk, readable by ``recover`` after a crash."""
        try:
            self._out.flush()
            os.fsync(self._file.fileno())
        except OSError as e:
            raise self._failed(e) from None

    def close(self) -> Path:
        """Finish the file (summary, indexes) and give it its final name."""
        if not self.closed:
            try:
                self._out.finish()
                os.fsync(self._file.fileno())
            except OSError as e:
                if self.recoverable:
                    self.abandon()
                else:
                    self.discard()
                raise CaptureError(f"finishing {self.part} failed: {e.strerror}") from None
            self._file.close()
            self.closed = True
            commit(self.part, self.path, self.inputs)
        return self.path

    def discard(self) -> None:
        """Drop an unfinished capture (a conversion that failed): nothing is left behind."""
        self._close_file()
        self.part.unlink(missing_ok=True)

    def abandon(self) -> None:
        """Stop writing after an error; a recoverable writer keeps its ``.part`` for ``recover``, a batch
        writer's temporary file is removed."""
        if not self.recoverable:
            self.discard()
            return
        if not self._file.closed:
            try:
                self._file.flush()
            except OSError:
                pass
        self._close_file()

    def _close_file(self) -> None:
        if not self._file.closed:
            try:
                self._file.close()
            except OSError:  # the buffer's last write into a full disk: the file is closed all the same
                pass
        self.closed = True

    def _json_schema(self) -> int:
        if self._json_schema_id is None:
            schema = {"type": "object", "title": "navhil frame", "properties": {"type": {"type": "string"}}}
            try:
                self._json_schema_id = self._out.schema("navhil.Frame", "jsonschema",
                                                        json.dumps(schema).encode())
            except OSError as e:
                raise self._failed(e) from None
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
def warn_on_stderr(text: str) -> None:
    print(f"navhil: warning: {text}", file=sys.stderr, flush=True)


class Capture:
    """Read a capture. A truncated file (no summary) is read up to where it ends; ``complete`` says
    which it was. A chunk that fails its CRC or does not decompress is skipped: ``warn`` is told once
    (default: a line on stderr), ``damage()`` lists it with the messages it held, and reading goes on
    with the next chunk."""

    def __init__(self, path: str | Path, warn: Any = warn_on_stderr) -> None:
        self.path = Path(path)
        self._warn = warn
        self._told: set[int] = set()
        try:
            self._mcap = McapFile(self.path)
        except OSError as e:
            raise CaptureError(f"cannot read {self.path}: {e.strerror}") from None
        if self._mcap.buf[:len(MAGIC)] != MAGIC:
            self._mcap.close()
            raise CaptureError(f"{self.path} is not an MCAP file")
        self.complete = self._mcap.complete
        self._metadata = {m.name: m.metadata for m in self._mcap.metadata}
        raw = self._metadata.get("navhil")
        if raw is None:
            self._mcap.close()
            raise CaptureError(f"{self.path} has no navhil metadata: not a navhil capture")
        meta = navhil_metadata(raw)
        if meta is None:
            self._mcap.close()
            raise CaptureError(f"{self.path}: its navhil metadata is damaged (origin_ns "
                               f"{raw.get('origin_ns')!r}): navhil recover can rewrite it with POSIX times")
        self.metadata: dict[str, Any] = meta
        self.origin_ns: int = meta.get("origin_ns", 0)
        self.devices: dict[str, dict[str, Any]] = meta.get("devices", {})
        self._tell()

    def _tell(self) -> None:
        for offset, d in self._mcap.damage.items():
            if offset not in self._told:
                self._told.add(offset)
                self._warn(f"{self.path}: {describe(self._damage_dict(d))}")

    def _messages(self, topics: list[str]) -> Iterator[tuple[Any, Message]]:
        """(channel, message) in log-time order, damaged chunks skipped (and told)."""
        for item in self._mcap.messages(topics):
            if len(self._mcap.damage) != len(self._told):
                self._tell()
            yield item
        self._tell()

    def verify(self) -> list[dict[str, Any]]:
        """Open every chunk once; the damage found (``damage()``)."""
        self._mcap.verify()
        self._tell()
        return self.damage()

    def damage(self) -> list[dict[str, Any]]:
        """What was skipped so far: one entry per damaged chunk or region, with the messages it held
        (per topic, when its index says) and its time span on the capture clock."""
        return [self._damage_dict(d) for _, d in sorted(self._mcap.damage.items())]

    def _damage_dict(self, d: Damage) -> dict[str, Any]:
        return damage_entry(d, self._mcap.channels, self.origin_ns)

    def t(self, log_time: int) -> float:
        return (log_time - self.origin_ns) / 1e9

    def topics(self) -> dict[str, tuple[str, int]]:
        """{topic: (schema name, message count)} ('' for the raw channels). A complete file's counts
        are its summary's; a truncated one's, those of the chunks that verified."""
        counts = self._mcap.counts or {}
        out: dict[str, tuple[str, int]] = {}
        for cid, ch in self._mcap.channels.items():
            schema = self._mcap.schemas.get(ch.schema_id)
            name, n = out.get(ch.topic, (schema.name if schema else "", 0))
            out[ch.topic] = (name, n + counts.get(cid, 0))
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
            try:
                fix = LocationFix.FromString(data)
                roll = pitch = math.nan
                if log_time in poses:
                    q = PoseInFrame.FromString(poses[log_time]).pose.orientation
                    roll, pitch, _ = _attitude(q.x, q.y, q.z, q.w)
            except DecodeError as e:
                raise CaptureError(f"{self.path}: a message on {prefix}/fix or {prefix}/pose does not "
                                   f"decode ({e})") from None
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
        self._mcap.close()

    def __enter__(self) -> Capture:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def navhil_metadata(raw: Mapping[str, str]) -> dict[str, Any] | None:
    """The ``navhil`` metadata record's values (JSON text each), or None when the ones reading depends
    on do not parse (metadata records carry no CRC: a flipped bit shows here)."""
    meta = {k: _json_or_text(v) for k, v in raw.items()}
    origin, devices = meta.get("origin_ns", 0), meta.get("devices", {})
    if not isinstance(origin, int) or isinstance(origin, bool) or not isinstance(devices, dict):
        return None
    return meta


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


def describe(d: Mapping[str, Any]) -> str:
    """One line for a damage entry of ``Capture.damage`` or ``Recovery.lost``."""
    span = ""
    if d.get("start") is not None and d.get("end") is not None:
        span = f", t {d['start']:.3f} to {d['end']:.3f} s"
    where = f"byte {d['offset']} ({d['bytes']} bytes{span})"
    if d.get("messages_lost") is None:
        lost = "the messages it held are not known"
    else:
        lost = f"{d['messages_lost']} messages lost"
        if d.get("topics"):
            lost += " (" + ", ".join(f"{t} {n}" for t, n in sorted(d["topics"].items())) + ")"
    return f"{d['reason']} at {where}: skipped, {lost}"


class NothingRecovered(CaptureError):
    """A recovery that found no message it could verify."""


@dataclass
class Recovery:
    """What ``recover`` kept (messages per topic) and lost (damage entries as ``Capture.damage`` gives
    them, messages whose channel was lost, bytes at the end cut short)."""

    kept: dict[str, int]
    lost: list[dict[str, Any]]
    orphaned: int
    tail: int
    complete_input: bool


def recover(src: str | Path, dst: str | Path) -> Recovery:
    """Rewrite a capture (an interrupted ``.part``, or a complete file with damage) as a complete one
    with every message of every chunk that verifies: damaged chunks and bytes that are no record are
    skipped, and the walk goes on to the end. The input is only read; the output is written to a
    temporary file of its own and renamed at the end. NothingRecovered when no message verifies (no
    output is written)."""
    src, dst = Path(src), Path(dst)
    check_output(dst, [src], "recovered capture")
    try:
        mf = McapFile(src)
    except OSError as e:
        raise CaptureError(f"cannot read {src}: {e.strerror}") from None
    try:
        if not mf.buf:  # a writer killed before its header reached the disk
            raise NothingRecovered(f"{src} is empty: nothing recovered")
        if mf.buf[:len(MAGIC)] != MAGIC:
            raise CaptureError(f"{src} is not an MCAP file: nothing to recover")
        kept: dict[str, int] = {}
        orphaned = 0
        try:
            with replacing(dst, [src]) as tmp, open(tmp, "wb") as f:
                out = _Out(f, f"navhil/{__version__} recover")
                schemas: dict[int, int] = {}
                channels: dict[int, tuple[int, str]] = {}
                names: set[str] = set()  # the metadata records written

                def keep(records: list[Any]) -> None:
                    nonlocal orphaned
                    for r in records:
                        if type(r) is Message:
                            ch = channels.get(r.channel_id)
                            if ch is None:
                                orphaned += 1
                                continue
                            out.message(ch[0], r.log_time, r.publish_time, r.data, r.sequence)
                            kept[ch[1]] = kept.get(ch[1], 0) + 1
                        elif type(r) is Schema:
                            if r.id not in schemas:
                                schemas[r.id] = out.schema(r.name, r.encoding, r.data)
                        elif type(r) is Metadata:
                            if r.name != "navhil" or navhil_metadata(r.metadata) is not None:
                                out.metadata(r.name, r.metadata)
                                names.add(r.name)
                        elif r.id not in channels:
                            channels[r.id] = (out.channel(r.topic, r.message_encoding,
                                                          schemas.get(r.schema_id, 0), r.metadata), r.topic)

                w = walk(mf.buf, keep)
                if not kept:
                    raise NothingRecovered(f"{src}: no message could be verified: nothing recovered")
                meta = next((navhil_metadata(m.metadata) for m in w.metadata if m.name == "navhil"), None)
                if "navhil" not in names or meta is None:  # damaged or lost: the times stay POSIX
                    meta = {"source": f"recover {src.name}: the navhil metadata was lost", "origin_ns": 0}
                    out.metadata("navhil", {k: json.dumps(v) for k, v in meta.items()})
                origin_ns = meta["origin_ns"]
                lost = [damage_entry(d, w.channels, origin_ns) for d in w.damage]
                out.metadata("navhil.recover", {"source": json.dumps(src.name), "lost": json.dumps(lost),
                                                "orphaned": json.dumps(orphaned), "tail": json.dumps(w.tail)})
                out.finish()
        except OSError as e:
            raise CaptureError(f"cannot recover {src} into {dst}: {e.strerror}") from None
    finally:
        mf.close()
    return Recovery(kept, lost, orphaned, w.tail, w.ended)


def damage_entry(d: Damage, channels: Mapping[int, Any], origin_ns: int) -> dict[str, Any]:
    """A damage record in the capture's terms: topics for channel ids, times on the capture clock."""
    topics = None
    if d.lost is not None:
        topics = {}
        for cid, n in d.lost.items():
            topic = channels[cid].topic if cid in channels else f"channel {cid}"
            topics[topic] = topics.get(topic, 0) + n
    return {"offset": d.offset, "bytes": d.length, "reason": d.reason, "messages_lost": d.messages,
            "topics": topics, "start": None if d.start_ns is None else (d.start_ns - origin_ns) / 1e9,
            "end": None if d.end_ns is None else (d.end_ns - origin_ns) / 1e9}
