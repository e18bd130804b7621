"""MCAP records read so that damage costs only itself.

``mcap``'s readers stop at the first chunk whose CRC or decompression fails. Here a file is read as a
list of chunks (from its summary when it has a readable one, else by walking its records from the
start), each chunk is verified (CRC of the uncompressed records, decompression, record structure) when
it is opened, and one that fails becomes a ``Damage`` entry, with the messages its message indexes say
it held, instead of an exception. A walk that meets bytes that are no record (a flipped length, a torn
write) looks for the next chunk that verifies and goes on from there. A file cut short (a writer that
was killed) ends at its last whole record; the bytes after it are its ``tail``.

The records are light tuples (``Schema``, ``Channel``, ``Message``, ``Metadata``) with the field names of
the MCAP specification.
"""

from __future__ import annotations

import heapq
import itertools
import mmap
import struct
import zlib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple

import lz4.frame
import numpy as np
import zstandard
from mcap.reader import make_reader

from tools.capture import _kernels

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = 1, 2, 3, 4, 5, 6, 7
OP_METADATA, OP_DATA_END = 0x0C, 0x0F
KNOWN_OPS = frozenset(range(0x01, 0x10))
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")  # opcode, length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK = struct.Struct("<QQQI")  # message start time, end time, uncompressed size, uncompressed CRC
MAX_UNCOMPRESSED = 1 << 31  # a chunk claiming more is no chunk this project wrote
_ZSTD = zstandard.ZstdDecompressor()


class Schema(NamedTuple):
    id: int
    name: str
    encoding: str
    data: bytes


class Channel(NamedTuple):
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


class Message(NamedTuple):
    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


class Metadata(NamedTuple):
    name: str
    metadata: dict[str, str]


@dataclass
class Damage:
    """Bytes that did not verify and were skipped: where, why, and what was lost with them."""

    offset: int
    length: int
    reason: str
    lost: dict[int, int] | None = None  # channel id -> messages, when an index says; None: not known
    start_ns: int | None = None  # log-time span of a lost chunk, when its header was readable
    end_ns: int | None = None

    @property
    def messages(self) -> int | None:
        return None if self.lost is None else sum(self.lost.values())


@dataclass
class ChunkRef:
    """Where one chunk's record lies, its log-time span, and the channels with messages in it
    (empty: not known, open it to see)."""

    offset: int
    length: int
    start_ns: int
    end_ns: int
    channels: frozenset[int] = frozenset()
    index: tuple[int, int] | None = None  # (offset, length) of its message index records


class BadRecord(Exception):
    """A record that does not parse or verify."""


class _Cursor:
    """Reads the fields of one record body; any read past its end is a BadRecord."""

    def __init__(self, buf: Any, pos: int, end: int) -> None:
        self.buf, self.pos, self.end = buf, pos, end

    def _take(self, n: int) -> int:
        p = self.pos
        if n < 0 or p + n > self.end:
            raise BadRecord("a field runs past the end of its record")
        self.pos = p + n
        return p

    def u16(self) -> int:
        return _U16.unpack_from(self.buf, self._take(2))[0]

    def u32(self) -> int:
        return _U32.unpack_from(self.buf, self._take(4))[0]

    def u64(self) -> int:
        return _U64.unpack_from(self.buf, self._take(8))[0]

    def raw(self, n: int) -> bytes:
        p = self._take(n)
        return bytes(self.buf[p:p + n])

    def text(self) -> str:
        try:
            return self.raw(self.u32()).decode("utf-8")
        except UnicodeDecodeError:
            raise BadRecord("a string is not UTF-8") from None

    def mapping(self) -> dict[str, str]:
        n = self.u32()
        end = self.pos + n
        if end > self.end:
            raise BadRecord("a map runs past the end of its record")
        out = {}
        while self.pos < end:
            k = self.text()
            out[k] = self.text()
        if self.pos != end:
            raise BadRecord("a map's length does not match its entries")
        return out


def _schema(c: _Cursor) -> Schema:
    return Schema(c.u16(), c.text(), c.text(), c.raw(c.u32()))


def _channel(c: _Cursor) -> Channel:
    return Channel(c.u16(), c.u16(), c.text(), c.text(), c.mapping())


def _metadata(c: _Cursor) -> Metadata:
    return Metadata(c.text(), c.mapping())


def _header(buf: Any, pos: int, size: int) -> tuple[int, int] | None:
    """(opcode, end) of the record at ``pos`` when a whole record of a known kind fits there."""
    if pos + 9 > size:
        return None
    op, length = _RECORD.unpack_from(buf, pos)
    end = pos + 9 + length
    if op not in KNOWN_OPS or end > size:
        return None
    return op, end


def chunk_records(buf: Any, pos: int, end: int, wanted: frozenset[int] | None = None
                  ) -> tuple[int, int, list[Any]]:
    """Open the chunk record whose body is ``buf[pos:end]``: (start ns, end ns, its records in order:
    Schema, Channel and Message tuples; with ``wanted``, only the messages of those channels, as the
    columns of a ``Picked``, the rest checked alike). BadRecord when it does not
    decompress, fails its CRC or holds something that is not a record."""
    c = _Cursor(buf, pos, end)
    start_ns, end_ns, size, crc = _CHUNK.unpack_from(buf, c._take(_CHUNK.size))
    compression = c.text()
    n = c.u64()
    if c.pos + n != end:
        raise BadRecord("the chunk's records do not fill its record")
    if size > MAX_UNCOMPRESSED:
        raise BadRecord("the chunk claims an impossible size")
    data = buf[c.pos:end]
    try:
        if compression == "zstd":
            records = _ZSTD.decompress(data, max_output_size=size)
        elif compression == "lz4":
            records = lz4.frame.decompress(data)
        elif compression == "":
            records = bytes(data)
        else:
            raise BadRecord(f"unknown compression {compression!r}")
    except (zstandard.ZstdError, RuntimeError, ValueError) as e:
        raise BadRecord(f"does not decompress ({compression}: {e})") from None
    if len(records) != size:
        raise BadRecord(f"decompresses to {len(records)} bytes, not the {size} it says")
    if crc and zlib.crc32(records) != crc:
        raise BadRecord("fails its CRC")
    return start_ns, end_ns, (_inner(records) if wanted is None else _inner_wanted(records, wanted))


class Picked(NamedTuple):
    """The messages of the wanted channels of one chunk, as columns: channel ids, log and publish times,
    and where each one's data starts and ends in ``records`` (the chunk's decompressed records)."""

    chans: np.ndarray
    logs: np.ndarray
    pubs: np.ndarray
    starts: np.ndarray
    ends: np.ndarray
    records: bytes


_SCAN_ERRORS = {_kernels.SCAN_CUT_SHORT: "a record inside the chunk is cut short",
                _kernels.SCAN_PAST_END: "a record inside the chunk runs past its end",
                _kernels.SCAN_SHORT_MESSAGE: "a message record is too short"}
_masks: dict[frozenset[int], np.ndarray] = {}


def _inner_wanted(records: bytes, wanted: frozenset[int]) -> Picked:
    """``_inner``'s checks of every record, keeping of the messages only those of ``wanted`` channels,
    without a Message each: the records walked by a kernel, the schema and channel records among them
    parsed here, in order, as ``_inner`` parses them."""
    mask = _masks.get(wanted)
    if mask is None:
        if len(_masks) > 64:
            _masks.clear()
        mask = _masks[wanted] = np.zeros(1 << 16, np.bool_)
        mask[[c for c in wanted if 0 <= c < 1 << 16]] = True
    size = len(records)
    cap = size // _kernels.MESSAGE_HEAD + 1
    chans, starts, ends = np.empty(cap, np.int64), np.empty(cap, np.int64), np.empty(cap, np.int64)
    logs, pubs = np.empty(cap, np.uint64), np.empty(cap, np.uint64)
    others = np.empty((size // 9 + 1, 3), np.int64)
    n, k, error, at = _kernels.chunk_messages(np.frombuffer(records, np.uint8), mask, chans, logs, pubs,
                                              starts, ends, others)
    for op, body, end in others[:k].tolist():
        (_schema if op == OP_SCHEMA else _channel)(_Cursor(records, body, end))
    if error:
        raise BadRecord(_SCAN_ERRORS.get(error) or f"holds a record of unknown kind {records[at]:#x}")
    return Picked(chans[:n], logs[:n], pubs[:n], starts[:n], ends[:n], records)


def _inner(records: bytes) -> list[Any]:
    out: list[Any] = []
    pos, size = 0, len(records)
    unpack_message = _MESSAGE.unpack_from
    while pos < size:
        if pos + 9 > size:
            raise BadRecord("a record inside the chunk is cut short")
        op, length = _RECORD.unpack_from(records, pos)
        body, end = pos + 9, pos + 9 + length
        if end > size:
            raise BadRecord("a record inside the chunk runs past its end")
        if op == OP_MESSAGE:
            if length < _MESSAGE.size:
                raise BadRecord("a message record is too short")
            out.append(Message(*unpack_message(records, body), records[body + _MESSAGE.size:end]))
        elif op == OP_SCHEMA:
            out.append(_schema(_Cursor(records, body, end)))
        elif op == OP_CHANNEL:
            out.append(_channel(_Cursor(records, body, end)))
        elif op not in KNOWN_OPS:
            raise BadRecord(f"holds a record of unknown kind {op:#x}")
        pos = end
    return out


def index_counts(buf: Any, pos: int, end: int) -> dict[int, int] | None:
    """Messages per channel that the message index records in ``buf[pos:end]`` list; None when they do
    not parse."""
    counts: dict[int, int] = {}
    while pos < end:
        head = _header(buf, pos, end)
        if head is None or head[0] != OP_MESSAGE_INDEX:
            return None
        c = _Cursor(buf, pos + 9, head[1])
        try:
            channel, n = c.u16(), c.u32()
        except BadRecord:
            return None
        if n % 16:
            return None
        counts[channel] = counts.get(channel, 0) + n // 16
        pos = head[1]
    return counts


def _following_index(buf: Any, pos: int, size: int) -> tuple[int, int]:
    """(offset, length) of the message index records that follow a chunk ending at ``pos``."""
    end = pos
    while (head := _header(buf, end, size)) is not None and head[0] == OP_MESSAGE_INDEX:
        end = head[1]
    return pos, end - pos


@dataclass
class Walk:
    """What a walk of a file's records from its start found: the chunks that verified, the records
    outside chunks, the damage between, and the tail cut short."""

    chunks: list[ChunkRef] = field(default_factory=list)
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    counts: dict[int, int] = field(default_factory=dict)  # channel id -> messages in verified chunks
    damage: list[Damage] = field(default_factory=list)
    tail: int = 0  # bytes at the end that hold no whole record (a writer stopped mid-record)
    ended: bool = False  # the data section's end record was reached


def walk(buf: Any, keep: Any = None) -> Walk:
    """Walk ``buf`` (a whole MCAP file's bytes) record by record. ``keep(records)`` is called with the
    records as they come in file order: a verified chunk's, or one schema, channel or metadata record
    outside chunks (recover writes them out as they come)."""
    w = Walk()
    size = len(buf)
    pos = len(MAGIC)
    while pos < size:
        head = _header(buf, pos, size)
        if head is None:
            nxt = next_chunk(buf, pos + 1)
            if nxt is None:
                if _cut_short(buf, pos, size):
                    w.tail = size - pos
                else:
                    w.damage.append(Damage(pos, size - pos, "bytes that are no MCAP record, to the end"))
                break
            w.damage.append(Damage(pos, nxt - pos, "bytes that are no MCAP record"))
            pos = nxt
            continue
        op, end = head
        try:
            if op == OP_CHUNK:
                start_ns, end_ns, records = chunk_records(buf, pos + 9, end)
                ids = set()
                for r in records:
                    if type(r) is Message:
                        ids.add(r.channel_id)
                        w.counts[r.channel_id] = w.counts.get(r.channel_id, 0) + 1
                    elif type(r) is Schema:
                        w.schemas.setdefault(r.id, r)
                    else:
                        w.channels.setdefault(r.id, r)
                ref = ChunkRef(pos, end - pos, start_ns, end_ns, frozenset(ids),
                               _following_index(buf, end, size))
                w.chunks.append(ref)
                if keep is not None:
                    keep(records)
            elif op == OP_SCHEMA:
                s = _schema(_Cursor(buf, pos + 9, end))
                w.schemas.setdefault(s.id, s)
                if keep is not None:
                    keep([s])
            elif op == OP_CHANNEL:
                ch = _channel(_Cursor(buf, pos + 9, end))
                w.channels.setdefault(ch.id, ch)
                if keep is not None:
                    keep([ch])
            elif op == OP_METADATA:
                m = _metadata(_Cursor(buf, pos + 9, end))
                w.metadata.append(m)
                if keep is not None:
                    keep([m])
            elif op == OP_DATA_END:
                w.ended = True
                break
        except BadRecord as e:
            lost = start = stop = None
            if op == OP_CHUNK:
                index = _following_index(buf, end, size)
                lost = index_counts(buf, index[0], index[0] + index[1])
                if end - pos >= 9 + _CHUNK.size:
                    start, stop = _U64.unpack_from(buf, pos + 9)[0], _U64.unpack_from(buf, pos + 17)[0]
            kind = {OP_CHUNK: "chunk", OP_SCHEMA: "schema", OP_CHANNEL: "channel",
                    OP_METADATA: "metadata record"}.get(op, "record")
            w.damage.append(Damage(pos, end - pos, f"{kind} damaged: {e}", lost, start, stop))
            if _header(buf, end, size) is None and end < size:
                nxt = next_chunk(buf, pos + 1)  # the record's length itself may be what broke
                if nxt is None:
                    w.tail = size - end
                    break
                end = nxt
        pos = end
    return w


def _cut_short(buf: Any, pos: int, size: int) -> bool:
    """Whether the bytes from ``pos`` are the start of one record that the end of the file cuts."""
    if pos + 9 > size:
        return True
    op, length = _RECORD.unpack_from(buf, pos)
    return op in KNOWN_OPS and pos + 9 + length > size


def next_chunk(buf: Any, start: int) -> int | None:
    """Offset of the first chunk at or after ``start`` that verifies, or None."""
    size = len(buf)
    pos = start
    while True:
        pos = buf.find(b"\x06", pos)
        if pos < 0:
            return None
        head = _header(buf, pos, size)
        if head is not None and head[1] - pos >= 9 + _CHUNK.size + 12:
            try:
                chunk_records(buf, pos + 9, head[1])
                return pos
            except (BadRecord, struct.error):
                pass
        pos += 1


class McapFile:
    """An MCAP file opened for damage-tolerant reading: its schemas, channels, metadata and chunks, from
    the summary of a complete file or from a walk of an incomplete one, and its messages in log-time
    order with every chunk verified as it is opened."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: IO[bytes] = open(path, "rb")  # closed by close()
        try:
            self.buf: Any = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        except (ValueError, OSError):  # an empty file cannot be mapped
            self.buf = b""
        self.damage: dict[int, Damage] = {}  # by offset, each once however often it is met
        self.complete = False
        self.tail = 0
        if self.buf[:len(MAGIC)] != MAGIC:
            return
        if not self._from_summary():
            self._from_walk()

    def _from_summary(self) -> bool:
        try:
            reader = make_reader(self._file, validate_crcs=False)
            summary = reader.get_summary()
            if summary is None:
                return False
            metadata = [Metadata(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        except Exception:  # no footer or no readable summary (the writer was stopped): walk the file
            return False
        self.schemas = {k: Schema(s.id, s.name, s.encoding, s.data) for k, s in summary.schemas.items()}
        self.channels = {k: Channel(c.id, c.schema_id, c.topic, c.message_encoding, dict(c.metadata))
                         for k, c in summary.channels.items()}
        self.metadata = metadata
        self.chunks = [ChunkRef(ci.chunk_start_offset, ci.chunk_length, ci.message_start_time,
                                ci.message_end_time, frozenset(ci.message_index_offsets),
                                (ci.chunk_start_offset + ci.chunk_length, ci.message_index_length))
                       for ci in summary.chunk_indexes]
        stats = summary.statistics
        self.counts = dict(stats.channel_message_counts) if stats is not None else None
        self.complete = True
        return True

    def _from_walk(self) -> None:
        w = walk(self.buf)
        self.schemas, self.channels, self.metadata = w.schemas, w.channels, w.metadata
        self.chunks, self.counts, self.tail = w.chunks, w.counts, w.tail
        for d in w.damage:
            self.damage.setdefault(d.offset, d)

    def chunk(self, ref: ChunkRef, wanted: frozenset[int] | None = None) -> list[Any] | None:
        """The records of one chunk (with ``wanted``: as ``chunk_records`` gives them), or None (and a
        ``damage`` entry) when it does not verify."""
        head = _header(self.buf, ref.offset, len(self.buf))
        try:
            if head is None or head[0] != OP_CHUNK or head[1] != ref.offset + ref.length:
                raise BadRecord("is not where the index says")
            return chunk_records(self.buf, ref.offset + 9, head[1], wanted)[2]
        except BadRecord as e:
            if ref.offset not in self.damage:
                lost = None
                if ref.index is not None:
                    lost = index_counts(self.buf, ref.index[0], ref.index[0] + ref.index[1])
                self.damage[ref.offset] = Damage(ref.offset, ref.length, f"chunk damaged: {e}", lost,
                                                 ref.start_ns, ref.end_ns)
            return None

    def verify(self) -> None:
        """Open every chunk once, so that ``damage`` lists all of it."""
        for ref in self.chunks:
            self.chunk(ref)

    def messages(self, topics: Iterable[str]) -> Iterator[tuple[Channel, Message]]:
        """(channel, message) of ``topics`` in log-time order (ties: file order, as ``mcap``'s reader
        gives them); a chunk is opened when the merge reaches its start time."""
        wanted = set(topics)
        ids = {cid for cid, ch in self.channels.items() if ch.topic in wanted}
        refs = sorted((r for r in self.chunks if not r.channels or r.channels & ids),
                      key=lambda r: (r.start_ns, r.offset))
        heap: list[tuple[int, int, int, Any]] = []
        k = 0
        channels = self.channels
        while k < len(refs) or heap:
            if k < len(refs) and (not heap or (refs[k].start_ns, refs[k].offset) <= heap[0][:2]):
                ref = refs[k]
                k += 1
                for i, r in enumerate(self.chunk(ref) or ()):
                    if type(r) is Message and r.channel_id in ids:
                        heap.append((r.log_time, ref.offset, i, r))
                heapq.heapify(heap)
                continue
            _, _, _, m = heapq.heappop(heap)
            yield channels[m.channel_id], m

    def message_columns(self, topics: Iterable[str]) -> tuple[list[int], list[int], list[bytes]] | None:
        """The messages ``messages`` gives for ``topics``, in its order, as log times, publish times and
        data, without a Message object each or the merge; None when a chunk holds a message older than
        the start its index gives (the merge's order is then not a plain sort: use ``messages``)."""
        return self.message_columns_each([topics])[0]

    def message_columns_each(self, groups: Sequence[Iterable[str]]
                             ) -> list[tuple[list[int], list[int], list[bytes]] | None]:
        """``message_columns`` of each group of topics, every chunk that holds any of them opened once."""
        by_topic: dict[str, set[int]] = {}
        for cid, ch in self.channels.items():
            by_topic.setdefault(ch.topic, set()).add(cid)
        group_ids = [frozenset(c for t in set(g) for c in by_topic.get(t, ())) for g in groups]
        ids = frozenset().union(*group_ids)
        refs = sorted((r for r in self.chunks if not r.channels or r.channels & ids),
                      key=lambda r: (r.start_ns, r.offset))
        columns = [_Columns() for _ in groups]
        for ref in refs:
            got = self.chunk(ref, ids)
            if not got or not len(got.chans):
                continue
            chans = got.chans
            if chans[0] == chans[-1] and (chans == chans[0]).all():  # a chunk of one channel (most)
                present = frozenset((int(chans[0]),))
            else:
                present = frozenset(np.unique(chans).tolist())
            for gids, col in zip(group_ids, columns, strict=True):
                if not gids & present:
                    continue
                if present <= gids:
                    rows = None  # every message the chunk gave
                elif len(gids) == 1:
                    rows = np.flatnonzero(chans == next(iter(gids)))
                else:
                    rows = np.flatnonzero(np.isin(chans, list(gids)))
                col.add(ref, got, rows)
        return [col.result() for col in columns]

    def close(self) -> None:
        if isinstance(self.buf, mmap.mmap):
            self.buf.close()
        self._file.close()


class _Columns:
    """One group's messages as ``McapFile.message_columns`` gathers them, chunk by chunk in the order of
    their (start, offset)."""

    def __init__(self) -> None:
        self.logs: list[int] = []
        self.pubs: list[int] = []
        self.datas: list[bytes] = []
        self.offsets: list[int] = []  # each message's chunk offset: the merge's tie-break
        self.ordered = True  # concatenated in the merge's order already: no sort needed
        self.failed = False  # a message older than its chunk's start: the merge's order is no plain sort
        self.last, self.last_offset = -1, -1

    def add(self, ref: ChunkRef, got: Picked, rows: np.ndarray | None) -> None:
        """The messages ``rows`` (None: all) of one chunk's ``got``."""
        if self.failed or (rows is not None and not len(rows)):
            return
        pick = (lambda a: a) if rows is None else (lambda a: a[rows])
        lt = pick(got.logs).tolist()
        if min(lt) < ref.start_ns:
            self.failed = True
            return
        if self.ordered and (lt[0] < self.last or (lt[0] == self.last and ref.offset < self.last_offset)
                             or any(b < a for a, b in itertools.pairwise(lt))):
            self.ordered = False
        self.last, self.last_offset = lt[-1], ref.offset
        self.logs += lt
        self.pubs += pick(got.pubs).tolist()
        records = got.records
        self.datas += [records[a:b] for a, b in zip(pick(got.starts).tolist(), pick(got.ends).tolist(),
                                                    strict=True)]
        self.offsets += [ref.offset] * len(lt)

    def result(self) -> tuple[list[int], list[int], list[bytes]] | None:
        if self.failed:
            return None
        logs, pubs, datas, offsets = self.logs, self.pubs, self.datas, self.offsets
        if not self.ordered:  # by (log time, chunk offset, place in the chunk), as the merge's heap
            order = sorted(range(len(logs)), key=lambda i: (logs[i], offsets[i], i))
            logs = [logs[i] for i in order]
            pubs = [pubs[i] for i in order]
            datas = [datas[i] for i in order]
        return logs, pubs, datas
