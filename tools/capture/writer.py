"""Captures written: MCAP files laid out as docs/capture-format.md says.

Per device one raw channel ``/{device}/raw`` with every byte read (message = the bytes of one read,
``log_time`` = arrival of its first byte), the decoded channels beside it (``/imu``, ``/gps/fix``,
``/compass/heading``, ``/{device}/messages``), solutions (``/nav/*``, simulation truth ``/truth/*``),
``/diagnostics`` and a metadata record ``navhil``.

Times in this API are seconds on the capture's clock, the clock of the frames' ``t``; MCAP log times are
``origin_ns + round(t * 1e9)`` and ``origin_ns`` is kept in the metadata, so reading (``reader``) gives
back the same ``t``. A capture is written to a file of its own and renamed to ``path`` only when it is
complete, so a file under its final name is always whole; the logger's (``recoverable``) keeps
everything up to its last ``flush`` and ``recover`` completes it.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Protocol

import can
import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf.message_factory import GetMessageClass
from mcap_protobuf.schema import build_file_descriptor_set

from drivers.frames import NO_FIX, Frame, GpsFrame, HeadingFrame, ImuFrame, SolutionFrame
from tools import __version__
from tools.capture import CAN_DEVICE, RAW_ENCODING, CaptureError, raw_topic
from tools.capture.atomic import commit, lock, part_path, temporary
from tools.capture.codecs import (
    LOG_LEVELS,
    can_text,
    frame_json,
    gps_column_payloads,
    gps_message,
    gps_payloads,
    heading_bytes,
    heading_payloads,
    imu_bytes,
    imu_payloads,
    solution_fix,
    solution_payloads,
    solution_pose,
    stamp,
)
from tools.capture.mcap_records import ENGINES, channel_record, schema_record
from tools.capture.schemas import Heading, Imu
from tools.errors import check_stop

if TYPE_CHECKING:
    from tools.capture.dumps.raw import Placed

CHUNK_SECONDS = 1.0  # of log time in one chunk at most: what one damaged chunk costs
_CHUNK_SPAN_NS = round(CHUNK_SECONDS * 1e9)
_BATCH = 4096  # messages handed to the record builder at once


class Tap(Protocol):
    """What sees every channel and message a ``CaptureWriter`` writes, as it writes them (a live view).
    ``schema`` is (name, encoding, data), or None for a channel without one (the raw channels). A tap
    must not block: the writer's caller is the logger's loop."""

    def channel(self, channel_id: int, topic: str, message_encoding: str,
                schema: tuple[str, str, bytes] | None, metadata: Mapping[str, str]) -> None: ...

    def message(self, channel_id: int, log_time_ns: int, data: bytes) -> None: ...


class ChunkedWriter:
    """MCAP records (``mcap_records``) whose chunks hold about ``CHUNK_SECONDS`` of log time, and whose
    schema and channel records are also written once outside any chunk: a chunk lost to damage then
    never hides what the messages of later chunks are.

    ``engine`` picks who builds the records: ``navhil`` (``mcap_records.RecordWriter``, the default) or
    ``mcap`` (the ``mcap`` package's writer, the same bytes, slower); the environment variable
    ``NAVHIL_MCAP_WRITER`` sets it for a whole process (tests compare the two on real commands)."""

    def __init__(self, file: IO[bytes], library: str, chunk_size: int = 1 << 20, compression: str = "zstd",
                 engine: str | None = None) -> None:
        self.file = file
        engine = engine or os.environ.get("NAVHIL_MCAP_WRITER") or "navhil"
        if engine not in ENGINES:
            raise CaptureError(f"NAVHIL_MCAP_WRITER={engine!r}: one of {', '.join(ENGINES)}")
        self.mcap = ENGINES[engine](file, chunk_size, compression)
        self.mcap.start(library=library)

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        self.flush()
        sid = self.mcap.register_schema(name, encoding, data)
        self.mcap.write_raw(schema_record(sid, name, encoding, data))
        return sid

    def channel(self, topic: str, encoding: str, schema_id: int, metadata: Mapping[str, str]) -> int:
        self.flush()
        cid = self.mcap.register_channel(topic, encoding, schema_id, dict(metadata))
        self.mcap.write_raw(channel_record(cid, topic, encoding, schema_id, metadata))
        return cid

    def message(self, channel: int, log_time: int, publish_time: int, data: bytes, sequence: int) -> None:
        self.mcap.add_messages(((channel, log_time, publish_time, data, sequence),), _CHUNK_SPAN_NS)

    def messages(self, messages: Iterable[tuple[int, int, int, bytes, int]]) -> None:
        """Many ``(channel, log_time, publish_time, data, sequence)``: the same bytes as ``message`` for
        each in turn."""
        self.mcap.add_messages(messages, _CHUNK_SPAN_NS)

    def arrays(self, cids: np.ndarray, logs: np.ndarray, pubs: np.ndarray, seqs: np.ndarray, blob: np.ndarray,
               starts: np.ndarray, ends: np.ndarray) -> None:
        """Many messages as columns (``mcap_records.RecordWriter.add_arrays``): the same bytes as
        ``messages`` of the same rows."""
        self.mcap.add_arrays(cids, logs, pubs, seqs, blob, starts, ends, _CHUNK_SPAN_NS)

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        self.mcap.add_metadata(name, dict(data))

    def flush(self) -> None:
        """End the chunk being built and hand everything to the file."""
        self.mcap.flush()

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
    first second leaves a valid capture.

    ``enu_origin`` (lat, lon in rad, height in m) fixes the origin of the poses' ENU frame, which is
    otherwise the first solution written: the parts of a split drive share their first part's."""

    def __init__(self, path: str | Path, metadata: Mapping[str, Any] | None = None, origin_ns: int = 0,
                 chunk_size: int = 1 << 20, recoverable: bool = False,
                 inputs: Iterable[str | Path] = (), tap: Tap | None = None,
                 enu_origin: tuple[float, float, float] | None = None) -> None:
        self.path = Path(path)
        self.tap = tap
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
        self._start_channels(enu_origin)
        meta = {"software": f"navhil {__version__}", **(metadata or {}), "origin_ns": self.origin_ns}
        try:
            self._out = ChunkedWriter(self._file, f"navhil/{__version__}", chunk_size)
            self._out.metadata("navhil", {k: json.dumps(v) for k, v in meta.items()})
            self._out.flush()
            if recoverable:
                os.fsync(self._file.fileno())
        except OSError as e:
            self.discard()
            raise CaptureError(f"cannot write {self.part}: {e.strerror}") from None

    def _start_channels(self, enu_origin: tuple[float, float, float] | None) -> None:
        """The state of a writer with no schema, channel or message yet (every writer's, file or not)."""
        self._schemas: dict[str, int] = {}
        self._schema_records: dict[int, tuple[str, str, bytes]] = {}
        self._channels: dict[str, int] = {}
        self._raw_ids: dict[str, int] = {}  # device -> its raw channel, once registered
        self._seq: dict[int, int] = {}
        # messages not yet handed to the record builder: handed over in one call (at most _BATCH, and
        # before anything that ends a chunk or writes outside one), the same bytes as one by one
        self._pending: list[tuple[int, int, int, bytes, int]] = []
        self._origin_llh: tuple[float, float, float] | None = enu_origin
        self._json_schema_id: int | None = None
        self._last_pose: tuple[SolutionFrame, tuple[float, float, float], Any] | None = None

    @property
    def enu_origin(self) -> tuple[float, float, float] | None:
        """The origin of the poses' ENU frame (None until the first solution)."""
        return self._origin_llh

    # --- low level -------------------------------------------------------------------------------
    def _failed(self, e: OSError) -> CaptureError:
        return CaptureError(f"writing {self.part} failed: {e.strerror}")

    def _schema(self, descriptor: Any) -> int:
        name = descriptor.full_name
        if name not in self._schemas:
            # MCAP's protobuf schema data: the FileDescriptorSet of the message's file and its imports
            data = build_file_descriptor_set(GetMessageClass(descriptor)).SerializeToString()
            self._schemas[name] = self._new_schema(name, "protobuf", data)
        return self._schemas[name]

    def _new_schema(self, name: str, encoding: str, data: bytes) -> int:
        self._drain()
        try:
            sid = self._out.schema(name, encoding, data)
        except OSError as e:
            raise self._failed(e) from None
        self._schema_records[sid] = (name, encoding, data)
        return sid

    def _channel(self, topic: str, encoding: str, schema_id: int = 0,
                 metadata: Mapping[str, str] | None = None) -> int:
        if topic not in self._channels:
            self._drain()
            try:
                self._channels[topic] = self._out.channel(topic, encoding, schema_id, metadata or {})
            except OSError as e:
                raise self._failed(e) from None
            if self.tap is not None:
                self.tap.channel(self._channels[topic], topic, encoding, self._schema_records.get(schema_id),
                                 metadata or {})
        return self._channels[topic]

    def _ns(self, t: float | None) -> int:
        if t is None or not math.isfinite(t):
            raise CaptureError("a message without a time cannot go into a capture")
        return max(0, self.origin_ns + round(t * 1e9))

    def _add(self, channel: int, t_ns: int, data: bytes, publish_ns: int | None = None) -> None:
        seq = self._seq.get(channel, 0)
        self._seq[channel] = seq + 1
        pending = self._pending
        pending.append((channel, t_ns, t_ns if publish_ns is None else publish_ns, data, seq))
        if len(pending) >= _BATCH:
            self._drain()
        if self.tap is not None:
            self.tap.message(channel, t_ns, data)

    def _drain(self) -> None:
        """Hand the pending messages to the record builder."""
        if self._pending:
            pending, self._pending = self._pending, []
            try:
                self._out.messages(pending)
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
        channel = self._raw_ids.get(device)
        if channel is None:
            channel = self._raw_ids[device] = self._channel(raw_topic(device), RAW_ENCODING,
                                                            metadata={"device": device})
        self._add(channel, t_ns, data if type(data) is bytes else bytes(data), publish_ns)

    def can(self, t: float, msg: can.Message) -> None:
        """One CAN frame, stored as its candump text (``18F02A80#0011...``), replayable and readable."""
        self._add(self._channel(raw_topic(CAN_DEVICE), RAW_ENCODING, metadata={"device": CAN_DEVICE}),
                  self._ns(t), can_text(msg))

    def frame(self, frame: Frame) -> None:
        """A decoded frame onto its channel (docs/capture-format.md#channels)."""
        t_ns = self._ns(frame.t)
        if isinstance(frame, ImuFrame):  # protobuf's bytes without building the message (codecs.imu_bytes)
            self._add(self._imu_channel(), t_ns, imu_bytes(frame, t_ns))
        elif isinstance(frame, HeadingFrame):
            self._add(self._heading_channel(), t_ns, heading_bytes(frame, t_ns))
        elif (isinstance(frame, GpsFrame) and frame.lat is not None and frame.lon is not None
              and frame.mode not in NO_FIX):
            self._proto("/gps/fix", gps_message(frame, t_ns), t_ns)
        elif isinstance(frame, SolutionFrame):
            self.solution(frame)
        else:  # no-fix epochs, replies, status: logged as they came, in JSON
            channel = self._channel(f"/{frame.device.split(':')[0]}/messages", "json",
                                    self._json_schema())
            self._add(channel, t_ns, frame_json(frame))

    def _imu_channel(self) -> int:
        channel = self._channels.get("/imu")  # the live path asks for it with every sample
        return self._channel("/imu", "protobuf", self._schema(Imu.DESCRIPTOR)) if channel is None else channel

    def _heading_channel(self) -> int:
        channel = self._channels.get("/compass/heading")
        if channel is None:
            channel = self._channel("/compass/heading", "protobuf", self._schema(Heading.DESCRIPTOR))
        return channel

    def _gps_channel(self) -> int:
        return self._channel("/gps/fix", "protobuf", self._schema(LocationFix.DESCRIPTOR))

    def json_message(self, topic: str, t: float, value: Mapping[str, Any], schema_name: str,
                     schema: Mapping[str, Any]) -> None:
        """One JSON message at ``t`` on ``topic``, whose JSON Schema ``schema`` is registered as
        ``schema_name`` with the channel (``/time/gps``)."""
        if topic not in self._channels:
            sid = self._schemas.get(schema_name)
            if sid is None:
                sid = self._schemas[schema_name] = self._new_schema(schema_name, "jsonschema",
                                                                    json.dumps(schema).encode())
            self._channel(topic, "json", sid)
        self._add(self._channels[topic], self._ns(t), json.dumps(value).encode())

    def frames(self, frames: Iterable[Frame]) -> None:
        for f in frames:
            self.frame(f)

    # --- the one path from a port's bytes into a capture: the live logger calls these per read, the
    # batch jobs (simulate, convert, import) through raw_through -------------------------------------
    def read(self, device: str, decoder: Any, t: float, data: bytes, t_read: float | None = None
             ) -> list[Frame]:
        """One read of ``device``'s port (first byte at ``t``, returned at ``t_read`` or None) onto its
        raw channel and through ``decoder``; the frames it completes go onto theirs and are returned."""
        return self.decoded(device, t, data, decoder.feed(data, t, t_read), t_read)

    def decoded(self, device: str, t: float, data: bytes, frames: Iterable[Frame],
                t_read: float | None = None) -> list[Frame]:
        """One read whose frames its source decoded already (a dump's retimer dates and decodes at
        once): the bytes onto the raw channel, then the frames; returns them."""
        self.raw(device, t, data, t_read)
        out = list(frames)
        self.frames(out)
        return out

    def decoded_many(self, device: str, reads: Iterable[tuple[float, bytes, Iterable[Frame]]]
                     ) -> float | None:
        """Many reads of ``device`` whose frames their source decoded already (first-byte time, bytes,
        frames): the same messages as ``decoded`` for each in turn, at less cost per message (the IMU
        samples serialised without building their protobuf messages). Returns the last read's time
        (None: there was none)."""
        raw_channel = None
        imu_channel = self._channels.get("/imu")
        add, ns = self._add, self._ns
        t = None
        for t, data, frames in reads:
            t_raw = ns(t)
            if raw_channel is None:
                raw_channel = self._channel(raw_topic(device), RAW_ENCODING, metadata={"device": device})
            add(raw_channel, t_raw, bytes(data))
            for f in frames:
                if imu_channel is not None and type(f) is ImuFrame:
                    t_ns = ns(f.t)
                    add(imu_channel, t_ns, imu_bytes(f, t_ns))
                else:
                    self.frame(f)
                    imu_channel = self._channels.get("/imu")
        return t

    def decoded_columns(self, device: str, placed: Placed) -> float | None:
        """The messages a dump's retimer completed (``dumps.raw.Placed``), each read onto the raw channel
        then its frames onto theirs: the same messages as ``decoded`` for each in turn, the IMU samples
        and headings serialised in bulk and every message handed to the record builder as columns.
        Returns the last read's time (None: there was none)."""
        k = len(placed.starts)
        if not k:
            return None
        cols, n = placed.frames, placed.n
        if not cols.groups:  # frames only (few): one by one
            if placed.publish is None:
                return self.decoded_many(device, placed.messages())
            for (t, data, frames), t_read in zip(placed.messages(), placed.publish.tolist(), strict=True):
                self.decoded(device, t, data, frames, None if t_read != t_read else t_read)
            return float(placed.times[-1])
        # the order written: read k, then its frames
        f0 = placed.f0
        at_raw = np.arange(k) + f0
        at_frame = np.arange(n) + np.searchsorted(f0, np.arange(n), side="right")
        total = k + n
        which = np.empty(total, np.int64)  # a channel of `keys`, or -1: a frame written by `frame`
        t_ns = np.empty(total, np.uint64)
        starts = np.empty(total, np.int64)
        ends = np.empty(total, np.int64)
        keys: list[Any] = [lambda: self._channel(raw_topic(device), RAW_ENCODING,
                                                 metadata={"device": device})]
        which[at_raw] = 0
        t_ns[at_raw] = self._ns_array(placed.times)
        pub_ns = t_ns
        if placed.publish is not None:  # as ``raw``: at least 1 ns after the log time
            pub_ns = np.empty(total, np.uint64)
            given = ~np.isnan(placed.publish)
            raw_ns = t_ns[at_raw]
            pub_raw = raw_ns.copy()
            pub_raw[given] = np.maximum(self._ns_array(placed.publish[given]), raw_ns[given] + 1)
            pub_ns[at_raw] = pub_raw
        starts[at_raw] = placed.starts - placed.offset
        ends[at_raw] = placed.ends - placed.offset
        blobs = [placed.data]
        size = len(placed.data)
        frame_ns = self._ns_array(placed.t[:n])
        group, row = cols.group[:n], cols.row[:n]
        objects = {}
        for g, grp in enumerate(cols.groups):
            sel = np.flatnonzero(group == g)
            if not len(sel):
                continue
            rows = row[sel]
            c = {name: col[rows] for name, col in grp.columns.items()}
            if grp.cls is ImuFrame:
                blob, bends = imu_payloads(frame_ns[sel], grp.device, grp.kind, c["accel"], c["gyro"],
                                           c.get("temperature"), c.get("status"), c.get("seq"),
                                           c.get("t_dev"))
                key = self._imu_channel
            elif grp.cls is HeadingFrame:
                blob, bends = heading_payloads(frame_ns[sel], grp.device, grp.kind, c["heading"],
                                               c.get("true"), c.get("deviation"), c.get("variation"))
                key = self._heading_channel
            elif grp.cls is GpsFrame:  # the fixes in bulk; no-fix epochs as frames, in JSON
                fix, blob, bends = gps_column_payloads(frame_ns[sel], grp.device, c, grp.unset)
                others = sel[~fix]
                for j, f in zip(others.tolist(), grp.frames(rows[~fix], placed.t[others].tolist()),
                                strict=True):
                    objects[int(at_frame[j])] = f
                which[at_frame[others]] = -1
                sel = sel[fix]
                if not len(sel):
                    continue
                key = self._gps_channel
            else:
                for j, f in zip(sel.tolist(), grp.frames(rows, placed.t[sel].tolist()), strict=True):
                    objects[int(at_frame[j])] = f
                which[at_frame[sel]] = -1
                continue
            which[at_frame[sel]] = len(keys)
            keys.append(key)
            t_ns[at_frame[sel]] = frame_ns[sel]
            if pub_ns is not t_ns:
                pub_ns[at_frame[sel]] = frame_ns[sel]
            starts[at_frame[sel]] = np.concatenate([[0], bends[:-1]]) + size
            ends[at_frame[sel]] = bends + size
            blobs.append(blob)
            size += len(blob)
        for j in np.flatnonzero(group < 0).tolist():
            objects[int(at_frame[j])] = placed.frame(j)
            which[at_frame[j]] = -1
        self._write_columns(keys, which, t_ns, np.concatenate(blobs), starts, ends, objects, pub_ns)
        return float(placed.times[-1])

    def _ns_array(self, t: np.ndarray) -> np.ndarray:
        """``_ns`` of each time."""
        if not np.isfinite(t).all():
            raise CaptureError("a message without a time cannot go into a capture")
        return np.maximum(0, self.origin_ns + np.rint(t * 1e9).astype(np.int64)).astype(np.uint64)

    def _write_columns(self, keys: list[Any], which: np.ndarray, t_ns: np.ndarray, blob: np.ndarray,
                       starts: np.ndarray, ends: np.ndarray, objects: dict[int, Frame],
                       pub_ns: np.ndarray | None = None) -> None:
        """Messages in order: message i on the channel ``keys[which[i]]()`` gives (registered when its
        first message comes, as one by one), data ``blob[starts[i]:ends[i]]``, publish time ``pub_ns[i]``
        (default the log time); where ``which`` is -1, the frame ``objects[i]`` through ``frame``."""
        if pub_ns is None:
            pub_ns = t_ns
        total = len(which)
        cids = np.full(len(keys), -1, np.int64)
        firsts = [np.flatnonzero(which == q) for q in range(len(keys))]
        stops = sorted(objects)
        i = 0
        o = 0  # next object
        while i < total:
            stop = stops[o] if o < len(stops) else total
            new = -1
            for q, pos in enumerate(firsts):
                if cids[q] < 0 and len(pos):
                    p = int(pos[np.searchsorted(pos, i)]) if pos[-1] >= i else total
                    if p < stop:
                        stop, new = p, q
            if stop > i:
                seg = slice(i, stop)
                ch = cids[which[seg]]
                seqs = np.empty(stop - i, np.uint64)
                for c in np.unique(ch).tolist():
                    m = ch == c
                    s0 = self._seq.get(c, 0)
                    seqs[m] = s0 + np.arange(int(m.sum()))
                    self._seq[c] = s0 + int(m.sum())
                self._drain()
                try:
                    self._out.arrays(ch, t_ns[seg], pub_ns[seg], seqs, blob, starts[seg], ends[seg])
                except OSError as e:
                    raise self._failed(e) from None
                if self.tap is not None:
                    for c, t, a, b in zip(ch.tolist(), t_ns[seg].tolist(), starts[seg].tolist(),
                                          ends[seg].tolist(), strict=True):
                        self.tap.message(c, t, blob[a:b].tobytes())
                i = stop
            if new >= 0:
                cids[new] = keys[new]()
            elif i < total:
                self.frame(objects[i])
                o += 1
                i += 1

    def can_read(self, decoder: Any, t: float, msg: can.Message) -> list[Frame]:
        """One CAN frame received at ``t`` onto ``/can/raw`` and through the J1939 ``decoder``
        (``feed_message``); returns the frames it completes."""
        msg.timestamp = t
        self.can(t, msg)
        out = list(decoder.feed_message(msg))
        self.frames(out)
        return out

    def finish_decoder(self, decoder: Any) -> list[Frame]:
        """The frames a decoder still held at the end of its input, written; returns them."""
        out = list(decoder.finish())
        self.frames(out)
        return out

    def raw_through(self, device: str, decoder: Any, reads: Iterable[tuple[float, float | None, bytes]]
                    ) -> float | None:
        """A whole input through ``read``: each read (first-byte time, delivery time or None, bytes: as
        ``Capture.reads`` gives them), then ``finish_decoder``. Returns the time of the last read (None:
        there was none)."""
        t = None
        if not hasattr(decoder, "feed_reads"):
            for t, t_read, data in reads:
                self.read(device, decoder, t, data, t_read)
        else:  # many reads at once through the batch decoder: the same frames, each after its read
            for group in _read_groups(reads):
                t = self._reads_columns(device, decoder, group)
        self.finish_decoder(decoder)
        return t

    def raw_columns_through(self, device: str, decoder: Any, t: np.ndarray, t_read: np.ndarray,
                            datas: list[bytes]) -> float | None:
        """``raw_through`` of reads given as columns (first-byte times, delivery times with NaN where
        there is none, the bytes of each), through a batch decoder (``feed_reads``): the same messages,
        in the same groups, without a tuple per read."""
        k = len(datas)
        sizes = np.fromiter(map(len, datas), np.int64, k)
        total = np.cumsum(sizes)
        a = 0
        while a < k:  # the groups of _read_groups: each ends with the read that takes it to READS_AT_ONCE
            before = int(total[a - 1]) if a else 0
            b = min(int(np.searchsorted(total, before + READS_AT_ONCE, side="left")), k - 1) + 1
            self._feed_columns(device, decoder, b"".join(datas[a:b]), total[a:b] - before, t[a:b],
                               t_read[a:b])
            a = b
        self.finish_decoder(decoder)
        return float(t[-1]) if k else None

    def _reads_columns(self, device: str, decoder: Any, reads: list[tuple[float, float | None, bytes]]
                       ) -> float:
        """``read`` of each of ``reads`` in turn (the same messages), through ``decoder.feed_reads``
        and ``decoded_columns``."""
        blobs = [d for _, _, d in reads]
        ends = np.cumsum(np.fromiter(map(len, blobs), np.int64, len(blobs)))
        t = np.array([r[0] for r in reads], np.float64)
        t_read = np.array([math.nan if r[1] is None else r[1] for r in reads], np.float64)
        self._feed_columns(device, decoder, b"".join(blobs), ends, t, t_read)
        return float(t[-1])

    def _feed_columns(self, device: str, decoder: Any, data: bytes, ends: np.ndarray, t: np.ndarray,
                      t_read: np.ndarray) -> None:
        """Reads (all their bytes, the end of each, first-byte and delivery times) through
        ``decoder.feed_reads`` and ``decoded_columns``."""
        from tools.capture.dumps.raw import WRITTEN_IN_BULK, Placed

        cols, done = decoder.feed_reads(data, ends, t, t_read)
        f0 = np.concatenate([np.zeros(1, np.int64), done[:-1]])
        placed = Placed(np.frombuffer(data, np.uint8), 0, ends - np.diff(ends, prepend=0), ends, t, f0,
                        cols.objects_except(WRITTEN_IN_BULK), cols.t, len(cols), t_read)
        self.decoded_columns(device, placed)

    def solution(self, s: SolutionFrame) -> None:
        """``/truth/fix`` + ``/truth/pose`` for simulation truth, ``/nav/fix`` + ``/nav/pose`` otherwise.
        The pose is in a local ENU frame whose origin (the first solution) is in the channel metadata."""
        prefix = "/truth" if s.device == "truth" else "/nav"
        t_ns = self._ns(s.t)
        if self._origin_llh is None:
            self._origin_llh = (s.lat, s.lon, s.height)
        self._proto(f"{prefix}/fix", solution_fix(s, t_ns), t_ns, {"method": s.kind})
        pose = solution_pose(s, t_ns, self._origin_llh)
        self._last_pose = (s, self._origin_llh, pose)  # a transform of the same solution takes it again
        self._proto(f"{prefix}/pose", pose, t_ns, self._pose_origin(prefix))

    def _pose_origin(self, prefix: str) -> dict[str, str] | None:
        """The ENU origin as ``{prefix}/pose``'s metadata, for its channel record (None once written)."""
        if f"{prefix}/pose" in self._channels:
            return None
        assert self._origin_llh is not None, "the origin is the first solution"
        lat0, lon0, h0 = self._origin_llh
        return {"frame": "enu", "lat0_deg": repr(math.degrees(lat0)), "lon0_deg": repr(math.degrees(lon0)),
                "h0_m": repr(h0)}

    def solution_columns(self, device: str, kind: str, t: np.ndarray, lat: np.ndarray, lon: np.ndarray,
                         height: np.ndarray, vel_enu: np.ndarray, roll: np.ndarray, pitch: np.ndarray,
                         heading: np.ndarray, aiding: Any = None, pos_std_enu: np.ndarray | None = None
                         ) -> None:
        """``solution`` then ``transform`` of each of many solutions of one producer (``device``) and
        method (``kind``), given as columns (``SolutionFrame``'s fields; ``vel_enu`` and ``pos_std_enu``
        ``(n, 3)``, NaN where a deviation is unknown; ``aiding`` a sequence of names or None for
        ``none``): the same messages, built in bulk (``codecs.solution_payloads``)."""
        n = len(t)
        if not n:
            return
        prefix = "/truth" if device == "truth" else "/nav"
        t_ns = self._ns_array(np.asarray(t, np.float64))
        if self._origin_llh is None:
            self._origin_llh = (float(lat[0]), float(lon[0]), float(height[0]))
        blob, ends = solution_payloads(t_ns, kind, prefix[1:], lat, lon, height, vel_enu, roll, pitch,
                                       heading, self._origin_llh, aiding, pos_std_enu)
        self._last_pose = None

        def pose_channel() -> int:
            return self._channel(f"{prefix}/pose", "protobuf", self._schema(PoseInFrame.DESCRIPTOR),
                                 self._pose_origin(prefix))

        keys: list[Any] = [
            lambda: self._channel(f"{prefix}/fix", "protobuf", self._schema(LocationFix.DESCRIPTOR),
                                  {"method": kind}),
            pose_channel,
            lambda: self._channel(f"{prefix}/tf", "protobuf", self._schema(FrameTransform.DESCRIPTOR),
                                  {"method": kind})]
        flat = ends.reshape(-1)
        starts = np.concatenate([np.zeros(1, np.int64), flat[:-1]])
        self._write_columns(keys, np.tile(np.arange(3), n), np.repeat(t_ns, 3), blob, starts, flat, {})

    def transform(self, s: SolutionFrame) -> None:
        """``/truth/tf`` or ``/nav/tf``: a ``foxglove.FrameTransform`` from ``enu`` (origin: the first
        solution, as for the poses) to the body frame ``truth`` / ``nav``, for the 3-D panel."""
        prefix = "truth" if s.device == "truth" else "nav"
        t_ns = self._ns(s.t)
        if self._origin_llh is None:
            self._origin_llh = (s.lat, s.lon, s.height)
        last = self._last_pose
        if last is not None and last[0] is s and last[1] == self._origin_llh:
            pose = last[2].pose
        else:
            pose = solution_pose(s, t_ns, self._origin_llh).pose
        msg = FrameTransform(parent_frame_id="enu", child_frame_id=prefix)
        stamp(msg, t_ns)
        msg.translation.CopyFrom(pose.position)
        msg.rotation.CopyFrom(pose.orientation)
        self._proto(f"/{prefix}/tf", msg, t_ns, {"method": s.kind})

    def log(self, t: float, level: str, text: str, name: str = "navhil") -> None:
        """One line of ``/diagnostics`` (``level``: debug, info, warning, error)."""
        t_ns = self._ns(t)
        msg = Log(level=LOG_LEVELS[level], message=text, name=name)
        stamp(msg, t_ns)
        self._proto("/diagnostics", msg, t_ns)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._drain()
        try:
            self._out.metadata(name, data)
        except OSError as e:
            raise self._failed(e) from None

    def flush(self) -> None:
        """Everything written so far is on disk, readable by ``recover`` after a crash."""
        self._drain()
        try:
            self._out.flush()
            os.fsync(self._file.fileno())
        except OSError as e:
            raise self._failed(e) from None

    def close(self) -> Path:
        """Finish the file (summary, indexes) and give it its final name."""
        if not self.closed:
            try:
                pending, self._pending = self._pending, []
                self._out.messages(pending)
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
            if not self.recoverable:
                try:
                    check_stop()  # a stop whose KeyboardInterrupt was swallowed still leaves no output
                except KeyboardInterrupt:
                    self.part.unlink(missing_ok=True)
                    raise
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
            self._json_schema_id = self._new_schema("navhil.Frame", "jsonschema", json.dumps(schema).encode())
        return self._json_schema_id

    def __enter__(self) -> CaptureWriter:
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abandon()


READS_AT_ONCE = 1 << 22  # bytes of reads fed to a batch decoder at once (memory stays bounded)


def _read_groups(reads: Iterable[tuple[float, float | None, bytes]]
                 ) -> Iterable[list[tuple[float, float | None, bytes]]]:
    """``reads`` in lists of about ``READS_AT_ONCE`` bytes."""
    group: list[tuple[float, float | None, bytes]] = []
    size = 0
    for r in reads:
        group.append(r)
        size += len(r[2])
        if size >= READS_AT_ONCE:
            yield group
            group, size = [], 0
    if group:
        yield group


class _NoRecords:
    """The record writer of a ``FeedWriter``: ids for schemas and channels, nothing written."""

    def __init__(self) -> None:
        self._ids = 0

    def _next(self) -> int:
        self._ids += 1
        return self._ids

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        return self._next()

    def channel(self, topic: str, encoding: str, schema_id: int, metadata: Mapping[str, str]) -> int:
        return self._next()

    def message(self, channel: int, log_time: int, publish_time: int, data: bytes, sequence: int) -> None:
        pass

    def messages(self, messages: Iterable[tuple[int, int, int, bytes, int]]) -> None:
        pass

    def arrays(self, *columns: Any) -> None:
        pass

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        pass

    def flush(self) -> None:
        pass

    def finish(self) -> None:
        pass


class FeedWriter(CaptureWriter):
    """A capture writer with no file, whose channels and messages go only to its ``tap``: a live view of
    streams that are not being recorded (``navhil simulate --live --view``, ``navhil replay --live``).
    The same step functions (``read``, ``can_read``, ``decoded``, ``frame``) decide what each channel
    carries as for a capture, so the view's messages are byte for byte what a capture would hold."""

    def __init__(self, tap: Tap, origin_ns: int = 0,
                 enu_origin: tuple[float, float, float] | None = None) -> None:
        # the state CaptureWriter.__init__ sets up, without its file
        self.path = self.part = Path(os.devnull)
        self.tap = tap
        self.recoverable = False
        self.inputs = []
        self.origin_ns = int(origin_ns)
        self.closed = False
        self._start_channels(enu_origin)
        self._out = _NoRecords()  # type: ignore[assignment]

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        pass

    def flush(self) -> None:
        pass

    def close(self) -> Path:
        self.closed = True
        return self.path

    def discard(self) -> None:
        self.closed = True

    def abandon(self) -> None:
        self.closed = True



def warm() -> None:
    """Compile the capture layer's numba kernels into their cache (IMU samples and headings serialised
    one and many, records laid out, a dump retimed), so that a logger's first seconds or a first
    convert do not wait for them."""
    import io

    from drivers import registry
    from tools.capture.dumps.raw import Retimer

    imu = ImuFrame("imu440", "S1", 0.0, (0.1, 0.2, 9.8), (0.01, 0.02, 0.03), temperature=25.0,
                   rate_temperature=(25.0, 25.0, 25.0), seq=1)
    heading = HeadingFrame("kvh", "HDM", 0.0, 1.0)
    imu_bytes(imu, 1)
    heading_bytes(heading, 1)
    t_ns = np.ones(1, np.int64)
    imu_payloads(t_ns, "imu440", "S1", np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1), np.zeros(1),
                 np.zeros(1, np.int64), np.zeros(1))
    heading_payloads(t_ns, "kvh", "HDM", np.zeros(1))
    gps_payloads(t_ns, "superstar2", np.zeros(1), np.zeros(1), ["3d"])
    out = ChunkedWriter(io.BytesIO(), "warm")
    out.messages([(1, 1, 1, b"x", 0), (1, 2, 2, b"y", 1)])
    out.finish()
    retimer = Retimer("imu440", registry.get("imu440").baud)
    retimer.feed_columns(registry.get("imu440").encode(imu) * 2)
    retimer.finish_columns()
