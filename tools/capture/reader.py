"""Captures read back: a capture's channels, its metadata, and its frames decoded afresh from the raw
channels by the drivers (so a decoder fix reaches old captures), with damaged chunks skipped and told.

A capture is one file, or a drive the logger split into parts (a folder or a glob: ``drive.parts``),
read as one: messages merged in log-time order across the parts, and each device's raw reads fed to
one decoder from the first part to the last, so a frame whose bytes a part boundary cut is decoded once.

Times are seconds on the capture's clock, as ``writer`` wrote them (``origin_ns`` in the metadata).
"""

from __future__ import annotations

import heapq
import json
import math
import sys
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf.message import DecodeError

from drivers import registry
from drivers.attitude import from_quaternion
from drivers.frames import SOLUTION_DTYPE, Frame
from drivers.j1939 import Decoder as J1939Decoder
from tools.capture import CAN_DEVICE, CaptureError, drive, raw_topic
from tools.capture.codecs import MESSAGE_CLASSES, can_message_or_none
from tools.capture.mcap_scan import MAGIC, Damage, McapFile, Message


def warn_on_stderr(text: str) -> None:
    print(f"navhil: warning: {text}", file=sys.stderr, flush=True)


class Capture:
    """Read a capture: a file, or a split drive's parts (a folder or a glob) as one. A truncated file
    (no summary) is read up to where it ends; ``complete`` says whether every file was whole. A chunk
    that fails its CRC or does not decompress is skipped: ``warn`` is told once (default: a line on
    stderr), ``damage()`` lists it with the messages it held, and reading goes on with the next
    chunk."""

    def __init__(self, path: str | Path, warn: Any = warn_on_stderr) -> None:
        self.path = Path(path)
        self._warn = warn
        self._told: set[tuple[int, int]] = set()
        self._prefetched: dict[str, tuple[list[int], list[int], list[bytes]] | None] = {}
        self.parts: list[Path] = drive.parts(path)  # one file, or the parts of a split drive in order
        self._files: list[McapFile] = []
        metas: list[dict[str, Any]] = []
        try:
            for p in self.parts:
                f, meta = _open(p)
                self._files.append(f)
                metas.append(meta)
            if len(self._files) > 1:
                _check_one_run(self.path, self.parts, metas, warn)
        except BaseException:
            self.close()
            raise
        self.complete = all(f.complete for f in self._files)
        self._mcap = self._files[0]
        self._metadata = {m.name: m.metadata for m in self._mcap.metadata}
        meta = metas[0]
        self.metadata: dict[str, Any] = meta
        self.part_metadata: list[dict[str, Any]] = metas  # each part's navhil record, in order
        self.origin_ns: int = meta.get("origin_ns", 0)
        self.devices: dict[str, dict[str, Any]] = meta.get("devices", {})
        self._tell()

    def records(self, name: str) -> list[dict[str, Any]]:
        """The metadata records called ``name`` of every part, in order, each value parsed as JSON."""
        return [{k: _json_or_text(v) for k, v in m.metadata.items()}
                for f in self._files for m in f.metadata if m.name == name]

    def _tell(self) -> None:
        for i, f in enumerate(self._files):
            for offset, d in f.damage.items():
                if (i, offset) not in self._told:
                    self._told.add((i, offset))
                    self._warn(f"{self.parts[i]}: {describe(self._damage_dict(i, d))}")

    def _damaged(self) -> int:
        return sum(len(f.damage) for f in self._files)

    def _messages(self, topics: list[str]) -> Iterator[tuple[Any, Message]]:
        """(channel, message) in log-time order across the parts (ties: the earlier part first), damaged
        chunks skipped (and told)."""
        if len(self._files) == 1:
            stream: Iterable[tuple[Any, Message]] = self._mcap.messages(topics)
        else:
            stream = heapq.merge(*(f.messages(topics) for f in self._files), key=_log_time)
        for item in stream:
            if self._damaged() != len(self._told):
                self._tell()
            yield item
        self._tell()

    def verify(self) -> list[dict[str, Any]]:
        """Open every chunk once; the damage found (``damage()``)."""
        for f in self._files:
            f.verify()
        self._tell()
        return self.damage()

    def damage(self) -> list[dict[str, Any]]:
        """What was skipped so far: one entry per damaged chunk or region, with the messages it held
        (per topic, when its index says) and its time span on the capture clock; for a drive of
        several parts, ``file`` says which part."""
        out = []
        for i, f in enumerate(self._files):
            for _, d in sorted(f.damage.items()):
                entry = self._damage_dict(i, d)
                if len(self._files) > 1:
                    entry["file"] = str(self.parts[i])
                out.append(entry)
        return out

    def _damage_dict(self, i: int, d: Damage) -> dict[str, Any]:
        return damage_entry(d, self._files[i].channels, self.origin_ns)

    def t(self, log_time: int) -> float:
        return (log_time - self.origin_ns) / 1e9

    def topics(self) -> dict[str, tuple[str, int]]:
        """{topic: (schema name, message count)} ('' for the raw channels). A complete file's counts
        are its summary's; a truncated one's, those of the chunks that verified."""
        out: dict[str, tuple[str, int]] = {}
        for f in self._files:
            counts = f.counts or {}
            for cid, ch in f.channels.items():
                schema = f.schemas.get(ch.schema_id)
                name, n = out.get(ch.topic, (schema.name if schema else "", 0))
                out[ch.topic] = (name or (schema.name if schema else ""), n + counts.get(cid, 0))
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
        columns = self._columns(raw_topic(device))
        if columns is not None:
            origin = self.origin_ns
            yield from zip([(lt - origin) / 1e9 for lt in columns[0]], columns[2], strict=True)
            return
        for _, m in self._messages([raw_topic(device)]):
            yield self.t(m.log_time), m.data

    def reads(self, device: str) -> Iterator[tuple[float, float | None, bytes]]:
        """Each read from ``device`` as (arrival of its first byte, when the read returned it or None
        where the capture does not say, bytes)."""
        columns = self._columns(raw_topic(device))
        if columns is not None:
            origin = self.origin_ns
            logs, pubs, datas = columns
            t_reads = [None if pt == lt else (pt - origin) / 1e9 for lt, pt in zip(logs, pubs, strict=True)]
            yield from zip([(lt - origin) / 1e9 for lt in logs], t_reads, datas, strict=True)
            return
        for _, m in self._messages([raw_topic(device)]):
            t_read = self.t(m.publish_time) if m.publish_time != m.log_time else None
            yield self.t(m.log_time), t_read, m.data

    def read_columns(self, device: str, shift: float = 0.0
                     ) -> tuple[np.ndarray, np.ndarray, list[bytes]] | None:
        """``reads`` of a one-file capture as columns, each time plus ``shift`` (s): first-byte times,
        delivery times (NaN where ``reads`` gives None), the bytes of each read; None where ``reads``
        must be used (a split drive, or an order that is no plain sort)."""
        columns = self._columns(raw_topic(device))
        if columns is None:
            return None
        origin = self.origin_ns
        logs, pubs, datas = columns
        try:
            lt = np.array(logs, np.int64) if logs else np.zeros(0, np.int64)
            pt = np.array(pubs, np.int64) if pubs else np.zeros(0, np.int64)
        except OverflowError:  # a time past int64 (a damaged writer's): Python's integers, read by read
            self._prefetched[raw_topic(device)] = columns
            return None
        t = (lt - origin) / 1e9 + shift
        t_read = np.where(pt == lt, np.nan, (pt - origin) / 1e9 + shift)
        return t, t_read, datas

    def _columns(self, topic: str) -> tuple[list[int], list[int], list[bytes]] | None:
        """One topic's messages of a one-file capture as ``McapFile.message_columns`` gives them (damage
        told), or None: read them through ``_messages``. A topic that ``prefetch`` read is taken from
        there, once."""
        if len(self._files) != 1:
            return None
        if topic in self._prefetched:
            return self._prefetched.pop(topic)
        columns = self._mcap.message_columns([topic])
        self._tell()
        return columns

    def prefetch(self, topics: Iterable[str]) -> None:
        """Read the messages of ``topics`` (of a one-file capture) in one pass over its chunks, each
        opened once, for the next ``raw``, ``reads`` or ``solutions`` of each to take: the same messages
        those read one topic at a time."""
        if len(self._files) != 1:
            return
        names = [t for t in dict.fromkeys(topics) if t not in self._prefetched]
        for t, columns in zip(names, self._mcap.message_columns_each([[t] for t in names]), strict=True):
            self._prefetched[t] = columns
        self._tell()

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
            return j1939, (f for t, data in self.raw(device) for f in can_frames(j1939, t, data))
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
        fix_columns = self._columns(f"{prefix}/fix")
        pose_columns = self._columns(f"{prefix}/pose") if fix_columns is not None else None
        if fix_columns is not None and pose_columns is not None:  # each topic in the merge's order
            fixes = dict(zip(fix_columns[0], fix_columns[2], strict=True))
            poses = dict(zip(pose_columns[0], pose_columns[2], strict=True))
        else:
            for channel, m in self._messages([f"{prefix}/fix", f"{prefix}/pose"]):
                (fixes if channel.topic.endswith("/fix") else poses)[m.log_time] = m.data
        out = np.zeros(len(fixes), SOLUTION_DTYPE)
        for i, (log_time, data) in enumerate(sorted(fixes.items())):
            try:
                fix = LocationFix.FromString(data)
                roll = pitch = math.nan
                if log_time in poses:
                    q = PoseInFrame.FromString(poses[log_time]).pose.orientation
                    roll, pitch, _ = from_quaternion(q.x, q.y, q.z, q.w)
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
        schema = self.topics().get(topic, ("", 0))[0]
        for channel, m in self._messages([topic]):
            try:
                if schema in MESSAGE_CLASSES:
                    yield self.t(m.log_time), MESSAGE_CLASSES[schema].FromString(m.data)
                elif schema == "navhil.Frame" or channel.message_encoding == "json":
                    yield self.t(m.log_time), json.loads(m.data)
                else:
                    yield self.t(m.log_time), m.data
            except (DecodeError, ValueError) as e:
                raise CaptureError(f"{self.path}: a message on {topic} does not decode ({e})") from None

    def close(self) -> None:
        for f in self._files:
            f.close()

    def __enter__(self) -> Capture:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def can_frames(decoder: J1939Decoder, t: float, data: bytes) -> list[Frame]:
    """The frames one ``/can/raw`` message completes through ``decoder``; text that is no CAN frame
    is counted (``unreadable_text``) and gives none (the message itself stays on the raw channel)."""
    msg = can_message_or_none(t, data)
    if msg is None:
        decoder.stats.count("unreadable_text")
        return []
    return decoder.feed_message(msg)


def _open(path: Path) -> tuple[McapFile, dict[str, Any]]:
    """One capture file opened, and its navhil record; CaptureError when it is none."""
    try:
        f = McapFile(path)
    except OSError as e:
        raise CaptureError(f"cannot read {path}: {e.strerror}") from None
    try:
        if f.buf[:len(MAGIC)] != MAGIC:
            raise CaptureError(f"{path} is not an MCAP file")
        raw = next((m.metadata for m in f.metadata if m.name == "navhil"), None)
        if raw is None:
            raise CaptureError(f"{path} has no navhil metadata: not a navhil capture")
        meta = navhil_metadata(raw)
        if meta is None:
            raise CaptureError(f"{path}: its navhil metadata is damaged (origin_ns "
                               f"{raw.get('origin_ns')!r}): navhil recover can rewrite it with POSIX times")
    except BaseException:
        f.close()
        raise
    return f, meta


def _check_one_run(path: Path, parts: list[Path], metas: list[dict[str, Any]], warn: Any) -> None:
    """Several files read as one drive must be the parts of one logger run (one clock, one decoder
    state carried from part to part); parts missing between them (deleted, lost) are told."""
    runs: dict[str, list[int]] = {}
    for p, m in zip(parts, metas, strict=True):
        part = m.get("part")
        if not isinstance(part, dict) or not isinstance(part.get("run"), str) \
                or not isinstance(part.get("index"), int):
            raise CaptureError(f"{path}: {p.name} is not a part of a split drive (navhil log --split-size "
                               "or --split-duration): give one capture, or the parts of one run")
        runs.setdefault(part["run"], []).append(part["index"])
    if len(runs) > 1:
        names = ", ".join(sorted(runs))
        raise CaptureError(f"{path} holds the parts of {len(runs)} runs ({names}): give one run's parts, "
                           f"e.g. {Path(str(path)) if Path(str(path)).is_dir() else Path(str(path)).parent}"
                           f"/{sorted(runs)[0]}-*.mcap")
    indexes = next(iter(runs.values()))
    if len(set(m.get("origin_ns") for m in metas)) > 1:
        raise CaptureError(f"{path}: its parts do not share one clock (origin_ns differs)")
    if len(set(indexes)) != len(indexes):
        raise CaptureError(f"{path}: a part is given twice (index {sorted(indexes)})")
    missing = sorted(set(range(min(indexes), max(indexes) + 1)) - set(indexes))
    if missing or min(indexes) != 0:
        gone = ([f"000-{min(indexes) - 1:03d}"] if min(indexes) else []) + [f"{k:03d}" for k in missing]
        warn(f"{path}: parts {', '.join(gone)} of the run are not there: the drive is read without them "
             "(a frame cut by a missing part is lost)")


def _log_time(item: tuple[Any, Message]) -> int:
    return item[1].log_time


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
