"""MCAP records built fast: the same calls as the ``mcap`` package's ``Writer`` (with its default options:
chunked, every index, statistics, summary offsets, chunk and summary CRCs, no data-section CRC) give the
same bytes, record for record, at a fraction of the cost per message.

Why a writer of our own: ``mcap``'s pure-Python writer builds each message through a dataclass, a
``BytesIO`` and five ``struct.pack`` calls, which made it nine tenths of ``navhil convert``; the compiled
writer of ``foxglove-sdk`` cannot store a message's publish time or sequence (the raw channels keep the
read's delivery time there) nor write a schema or channel record outside a chunk, which the capture
layout needs (docs/capture-format.md#chunks-and-damage). Here a message is one precompiled ``struct``
pack and two list appends; a chunk's records are joined once when it is closed, its message indexes
packed in one call per channel.

``add_messages`` takes many messages at once (the same bytes as ``add_message`` for each in turn) with an
optional log-time span at which a chunk is cut before the message that would exceed it, which is what
``writer.ChunkedWriter`` needs; ``McapPackageRecords`` puts the ``mcap`` package's own writer behind the
same calls, the reference the tests compare bytes with.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable, Mapping
from operator import itemgetter
from typing import IO, Any

import lz4.frame
import numpy as np
import zstandard

from tools.capture import _kernels

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log time, publish time
_RECORD_HEAD = struct.Struct("<BQ")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")

COMPRESSIONS = ("zstd", "lz4", "")
_CID, _LOG, _PUB, _DATA, _SEQ = (itemgetter(k) for k in range(5))  # of (channel, log, publish, data, seq)


def _string(s: str) -> bytes:
    b = s.encode()
    return _U32.pack(len(b)) + b


def _record(opcode: int, body: bytes) -> bytes:
    return _RECORD_HEAD.pack(opcode, len(body)) + body


def _string_map(m: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in m.items())
    return _U32.pack(len(body)) + body


def header_record(profile: str, library: str) -> bytes:
    return _record(OP_HEADER, _string(profile) + _string(library))


def schema_record(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return _record(OP_SCHEMA, _U16.pack(schema_id) + _string(name) + _string(encoding)
                   + _U32.pack(len(data)) + bytes(data))


def channel_record(channel_id: int, topic: str, encoding: str, schema_id: int,
                   metadata: Mapping[str, str]) -> bytes:
    return _record(OP_CHANNEL, struct.pack("<HH", channel_id, schema_id) + _string(topic) + _string(encoding)
                   + _string_map(metadata))


def metadata_record(name: str, data: Mapping[str, str]) -> bytes:
    return _record(OP_METADATA, _string(name) + _string_map(data))


def _compressor(compression: str) -> Any:
    if compression == "zstd":
        return zstandard.ZstdCompressor(level=3).compress  # what zstandard.compress makes each call
    if compression == "lz4":
        return lz4.frame.compress
    if compression == "":
        return bytes
    raise ValueError(f"unknown MCAP chunk compression {compression!r}: one of zstd, lz4 or ''")


class RecordWriter:
    """An MCAP file written to ``stream`` (seekable position, ``tell``): chunks of at most about
    ``chunk_size`` bytes of records, compressed with ``compression`` (``zstd``, ``lz4`` or ``""``).

    ``write_raw`` puts bytes straight into the file between records (a record of its own outside any
    chunk); it does not end the chunk being built, as metadata does not."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 1 << 20, compression: str = "zstd") -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression = compression
        self._compress = _compressor(compression)
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._channel_ids: set[int] = set()
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._metadata_count = 0
        self._counts: dict[int, int] = {}  # messages per channel, in the order of each one's first
        self._message_count = 0
        self._start = self._end = 0  # log times of the whole file
        self._reset_chunk()

    def _reset_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._size = 0  # bytes of records in the chunk
        self._messages = 0
        self._c_start = self._c_end = 0
        # per message of the chunk, in pieces: channel, log time, offset in the chunk's records
        self._index: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    # --- the calls of mcap.writer.Writer -------------------------------------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        self._stream.write(MAGIC + header_record(profile, library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        rec = schema_record(sid, name, encoding, data)
        self._schemas.append(rec)
        self._in_chunk(rec)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None) -> int:
        cid = len(self._channels) + 1
        rec = channel_record(cid, topic, message_encoding, schema_id, metadata or {})
        self._channels.append(rec)
        self._channel_ids.add(cid)
        self._in_chunk(rec)
        return cid

    def _in_chunk(self, rec: bytes) -> None:
        self._parts.append(rec)
        self._size += len(rec)
        if self._size > self._chunk_size:
            self._close_chunk()

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        self.add_messages(((channel_id, log_time, publish_time, data, sequence),))

    def add_messages(self, messages: Iterable[tuple[int, int, int, bytes, int]],
                     cut_span_ns: int | None = None) -> None:
        """Each ``(channel, log_time, publish_time, data, sequence)`` as ``add_message`` would write it.
        With ``cut_span_ns``, the chunk being built (when it holds messages) is closed first whenever
        the message would make its log times span more than that."""
        rows = messages if isinstance(messages, list) else list(messages)
        n = len(rows)
        if not n:
            return
        datas = list(map(_DATA, rows))
        ends = np.fromiter(map(len, datas), np.int64, n).cumsum()
        starts = np.empty(n, np.int64)
        starts[0] = 0
        starts[1:] = ends[:-1]
        def column(field: Any, dtype: Any) -> np.ndarray:
            return np.fromiter(map(field, rows), dtype, n)

        self.add_arrays(column(_CID, np.int64), column(_LOG, np.uint64), column(_PUB, np.uint64),
                        column(_SEQ, np.uint64), b"".join(datas), starts, ends, cut_span_ns)

    def add_arrays(self, cids: np.ndarray, logs: np.ndarray, pubs: np.ndarray, seqs: np.ndarray,
                   blob: bytes | np.ndarray, starts: np.ndarray, ends: np.ndarray,
                   cut_span_ns: int | None = None) -> None:
        """Messages as columns (message j's data is ``blob[starts[j]:ends[j]]``; ``logs``, ``pubs`` and
        ``seqs`` uint64, ``cids``, ``starts`` and ``ends`` int64): the same records as ``add_messages``
        of the same rows, laid out by one kernel call (which says where chunks close)."""
        total = len(cids)
        if not total:
            return
        data = np.frombuffer(blob, np.uint8) if isinstance(blob, bytes | bytearray | memoryview) else blob
        out = np.empty(int((ends - starts).sum()) + _kernels.MESSAGE_HEAD * total, np.uint8)
        offsets = np.empty(total, np.int64)
        closes = np.empty((total + 1, 6), np.uint64)
        r, size, n, c0, c1, used = _kernels.messages(
            cids, logs, pubs, seqs, data, starts, ends, self._size, self._messages, np.uint64(self._c_start),
            np.uint64(self._c_end), self._chunk_size, cut_span_ns is not None, np.uint64(cut_span_ns or 0),
            out, offsets, closes)
        i = at = 0
        for j, end, *state in closes[:r].tolist():
            if j > i:
                self._parts.append(out[at:end].tobytes())
                self._index.append((cids[i:j], logs[i:j], offsets[i:j]))
            self._size, self._messages, self._c_start, self._c_end = state
            self._close_chunk()
            i, at = j, end
        if total > i:
            self._parts.append(out[at:used].tobytes())
            self._index.append((cids[i:].copy(), logs[i:].copy(), offsets[i:]))
        self._size, self._messages, self._c_start, self._c_end = size, n, int(c0), int(c1)

    @property
    def chunk_messages(self) -> int:
        """Messages in the chunk being built."""
        return self._messages

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        offset = self._stream.tell()
        rec = metadata_record(name, data)
        self._stream.write(rec)
        self._metadata_count += 1
        self._metadata_indexes.append(_record(OP_METADATA_INDEX, struct.pack("<QQ", offset, len(rec))
                                              + _string(name)))

    def write_raw(self, data: bytes) -> None:
        self._stream.write(data)

    def flush(self) -> None:
        """End the chunk being built (when it holds a message) and flush the stream."""
        self._close_chunk()
        self._stream.flush()

    def _close_chunk(self) -> None:
        if not self._messages:
            return  # its schema and channel records stay for the next chunk, as mcap's do
        raw = b"".join(self._parts)
        data = self._compress(raw)
        comp = _string(self._compression)
        body_head = struct.pack("<QQQI", self._c_start, self._c_end, len(raw), zlib.crc32(raw))
        length = len(body_head) + len(comp) + 8 + len(data)
        stream = self._stream
        chunk_start = stream.tell()
        chunk = (_RECORD_HEAD.pack(OP_CHUNK, length), body_head, comp, _U64.pack(len(data)), data)
        chunk_length = 9 + length
        index_start = chunk_start + chunk_length
        pieces = self._index
        if len(pieces) == 1:
            cids, logs, offs = pieces[0]
        else:
            cids, logs, offs = (np.concatenate([p[k] for p in pieces]) for k in range(3))
        chans = np.empty(len(cids), np.int64)
        per = np.empty(len(cids), np.int64)
        records = np.empty(31 * len(cids), np.uint8)  # at most a 15-byte head and 16 bytes a message
        nch, used = _kernels.message_indexes(cids, logs, offs, chans, per, records)
        counts = self._counts
        offsets = []
        at = 0
        for cid, m in zip(chans[:nch].tolist(), per[:nch].tolist(), strict=True):
            offsets.append(struct.pack("<HQ", cid, index_start + at))
            at += 15 + 16 * m
            counts[cid] = counts.get(cid, 0) + m  # the file's statistics, in each channel's first order
        stream.write(b"".join((*chunk, records[:used].tobytes())))  # the chunk, then its message indexes
        if self._message_count:
            self._start, self._end = min(self._start, self._c_start), max(self._end, self._c_end)
        else:
            self._start, self._end = self._c_start, self._c_end
        self._message_count += self._messages
        self._chunk_indexes.append(_record(
            OP_CHUNK_INDEX,
            struct.pack("<QQQQI", self._c_start, self._c_end, chunk_start, chunk_length, 10 * len(offsets))
            + b"".join(offsets) + _U64.pack(at) + comp + struct.pack("<QQ", len(data), len(raw))))
        self._reset_chunk()

    def finish(self) -> None:
        """The last chunk, the data end, the summary and the footer (the stream is left open)."""
        self._close_chunk()
        stream = self._stream
        stream.write(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = stream.tell()
        groups = []
        out = []
        at = summary_start
        stats = (struct.pack("<QHIIIIQQI", self._message_count, len(self._schemas), len(self._channels), 0,
                             self._metadata_count, len(self._chunk_indexes), self._start, self._end,
                             10 * len(self._counts))
                 + b"".join(struct.pack("<HQ", c, k) for c, k in self._counts.items()))
        for opcode, records in ((OP_SCHEMA, self._schemas), (OP_CHANNEL, self._channels),
                                (OP_STATISTICS, [_record(OP_STATISTICS, stats)]),
                                (OP_CHUNK_INDEX, self._chunk_indexes), (OP_ATTACHMENT_INDEX, []),
                                (OP_METADATA_INDEX, self._metadata_indexes)):
            group = b"".join(records)
            groups.append(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", opcode, at, len(group))))
            out.append(group)
            at += len(group)
        summary_offset_start = at
        summary = b"".join(out) + b"".join(groups)
        footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start if summary else 0,
                                  summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        stream.write(summary + footer_head + _U32.pack(crc) + MAGIC)


class McapPackageRecords:
    """The ``mcap`` package's ``Writer`` behind ``RecordWriter``'s calls: the reference whose bytes
    ``RecordWriter`` must give (tests, benchmarks)."""

    def __init__(self, stream: IO[bytes], chunk_size: int = 1 << 20, compression: str = "zstd") -> None:
        from mcap.writer import CompressionType, Writer

        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}
        self._stream = stream
        self._w = Writer(stream, chunk_size=chunk_size, compression=kinds[compression])
        self._c_start = self._c_end = 0
        self._messages = 0
        self.add_metadata = self._w.add_metadata
        self.finish = self._w.finish

    def start(self, profile: str = "", library: str = "") -> None:
        self._w.start(profile, library)

    def _tracked(self, call: Any, *args: Any) -> Any:
        # whether mcap closed the chunk (its records passed chunk_size) shows as bytes in the stream
        before = self._stream.tell()
        out = call(*args)
        if self._stream.tell() != before:
            self._messages = 0
        return out

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        return self._tracked(self._w.register_schema, name, encoding, data)

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None) -> int:
        return self._tracked(self._w.register_channel, topic, message_encoding, schema_id,
                             dict(metadata or {}))

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        self.add_messages(((channel_id, log_time, publish_time, data, sequence),))

    def add_messages(self, messages: Iterable[tuple[int, int, int, bytes, int]],
                     cut_span_ns: int | None = None) -> None:
        # mcap closes a chunk when its records pass chunk_size; the span rule is kept here alongside
        for cid, log, pub, data, seq in messages:
            if self._messages:
                lo, hi = min(self._c_start, log), max(self._c_end, log)
                if cut_span_ns is not None and hi - lo > cut_span_ns:
                    self.flush()
                    lo = hi = log
                self._c_start, self._c_end = lo, hi
            else:
                self._c_start = self._c_end = log
            self._messages += 1
            self._tracked(self._w.add_message, cid, log, data, pub, seq)

    def add_arrays(self, cids: np.ndarray, logs: np.ndarray, pubs: np.ndarray, seqs: np.ndarray,
                   blob: bytes | np.ndarray, starts: np.ndarray, ends: np.ndarray,
                   cut_span_ns: int | None = None) -> None:
        data = bytes(blob)
        self.add_messages(zip(cids.tolist(), logs.tolist(), pubs.tolist(),
                              [data[a:b] for a, b in zip(starts.tolist(), ends.tolist(), strict=True)],
                              seqs.tolist(), strict=True), cut_span_ns)

    @property
    def chunk_messages(self) -> int:
        return self._messages

    def write_raw(self, data: bytes) -> None:
        self._stream.write(data)

    def flush(self) -> None:
        self._w.flush()
        self._messages = 0


ENGINES = {"navhil": RecordWriter, "mcap": McapPackageRecords}
