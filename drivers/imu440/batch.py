"""Whole-input decoding of a 440-series stream (``drivers.batch``): the kernel finds the 0x5555 packets,
checks their CRC, length and type, follows the S1/S2 counter, and records the output packets (S*, A*,
N*: fixed layouts) for column-wise frames; replies and commands (variable payloads) go through the
streaming ``_read``. The unframed ``UUPK`` ping (``bare_ping``) is left to the streaming decoder."""

from __future__ import annotations

import struct

import numba
import numpy as np

from drivers.batch import (
    END,
    MORE,
    N_COMMON,
    SLOW,
    ST_CHECKSUM,
    ST_DISCARDED,
    ST_RESYNCS,
    ST_UNKNOWN,
    BatchMixin,
    Columns,
    Group,
    TableColumns,
    gather,
)
from drivers.binary import _STRUCT
from drivers.frames import Frame, MessageFrame
from drivers.imu440 import codec
from drivers.imu440.messages import FIXED_LENGTH, MESSAGES, MIN_LENGTH, TYPE_BYTES

COUNTERS = ("bad_length", "counter_resets", "counter_wraps", "counter_repeats", "packets_lost")
_BAD_LENGTH, _RESETS, _WRAPS, _REPEATS, _LOST = range(N_COMMON, N_COMMON + 5)
_KINDS = [m.kind for m in MESSAGES]


def _crc_table() -> np.ndarray:
    table = np.zeros(256, np.int64)
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else c << 1
        table[b] = c & 0xFFFF
    return table


def _tables() -> tuple[np.ndarray, ...]:
    kind_of = np.full(1 << 16, -1, np.int64)
    fixed = np.full(len(_KINDS), -1, np.int64)
    minlen = np.zeros(len(_KINDS), np.int64)
    fast = np.zeros(len(_KINDS), np.bool_)
    counted = np.full(len(_KINDS), -1, np.int64)
    seq_off = np.zeros(len(_KINDS), np.int64)
    for c, m in enumerate(MESSAGES):
        kind_of[int.from_bytes(TYPE_BYTES[m.kind], "big")] = c
        fixed[c] = FIXED_LENGTH.get(m.kind, -1)
        minlen[c] = MIN_LENGTH.get(m.kind, 0)
        fast[c] = m.frame is not MessageFrame and m.decode_extra is None and m.kind in FIXED_LENGTH
        if m.kind in codec.COUNTED:
            counted[c] = codec.COUNTED.index(m.kind)
            off = 0
            for f in m.fields:  # the counter's byte offset in the payload
                if f.target == "seq":
                    break
                off += struct.calcsize(">" + _STRUCT[f.wire])
            seq_off[c] = off
    return kind_of, fixed, minlen, fast, counted, seq_off


_CRC = _crc_table()
_KIND_OF, _FIXED, _MINLEN, _FAST, _COUNTED, _SEQ_OFF = _tables()


@numba.njit(cache=True)
def _scan(d, i, in_sync, k, pos, code, st, last_seq, kind_of, fixed, minlen, fast, counted, seq_off,
          crc_table):  # pragma: no cover - compiled
    n_end = d.shape[0]
    while i < n_end:
        j = i
        while j + 1 < n_end and not (d[j] == 0x55 and d[j + 1] == 0x55):
            j += 1
        if j + 1 >= n_end:  # no preamble: keep a trailing 0x55, it may be the first half of one
            if d[n_end - 1] == 0x55 and n_end - 1 >= i:
                j = n_end - 1
            else:
                if in_sync:
                    st[ST_RESYNCS] += 1
                    in_sync = False
                st[ST_DISCARDED] += n_end - i
                return n_end, in_sync, END, k
        if j > i:
            if in_sync:
                st[ST_RESYNCS] += 1
                in_sync = False
            st[ST_DISCARDED] += j - i
            i = j
        avail = n_end - i
        if avail < 5:
            return i, in_sync, MORE, k
        n = np.int64(d[i + 4])
        if avail < n + 7:
            return i, in_sync, MORE, k
        crc = np.int64(0x1D0F)
        for p in range(i + 2, i + 5 + n):
            crc = ((crc << 8) & 0xFFFF) ^ crc_table[((crc >> 8) ^ d[p]) & 0xFF]
        if crc != (np.int64(d[i + 5 + n]) << 8 | d[i + 6 + n]):
            st[ST_CHECKSUM] += 1
            if in_sync:
                st[ST_RESYNCS] += 1
                in_sync = False
            st[ST_DISCARDED] += 1
            i += 1
            continue
        c = kind_of[np.int64(d[i + 2]) << 8 | d[i + 3]]
        if c < 0:
            st[ST_UNKNOWN] += 1
            in_sync = True
            i += n + 7
            continue
        if (fixed[c] >= 0 and n != fixed[c]) or n < minlen[c]:
            st[_BAD_LENGTH] += 1
            if in_sync:
                st[ST_RESYNCS] += 1
                in_sync = False
            st[ST_DISCARDED] += 1
            i += 1
            continue
        if not fast[c]:
            return i, in_sync, SLOW, k
        ci = counted[c]
        if ci >= 0:
            q = i + 5 + seq_off[c]
            seq = np.int64(d[q]) << 8 | d[q + 1]
            last = last_seq[ci]
            last_seq[ci] = seq
            if last >= 0:
                step = (seq - last) % 65536
                if step >= 32768:
                    st[_RESETS] += 1
                else:
                    if seq < last:
                        st[_WRAPS] += 1
                    if step == 0:
                        st[_REPEATS] += 1
                    elif step > 1:
                        st[_LOST] += step - 1
        pos[k] = i
        code[k] = c
        k += 1
        in_sync = True
        i += n + 7
    return i, in_sync, END, k


@numba.njit(cache=True)
def _scan_reads(d, ends, r, i, in_sync, k, done, stops, pos, code, st, last_seq, kind_of, fixed, minlen, fast,
                counted, seq_off, crc_table):  # pragma: no cover - compiled
    """``_scan`` read by read (``BatchMixin.feed_reads``): up to each read's end in turn."""
    while r < ends.shape[0]:
        i, in_sync, stop, k = _scan(d[:ends[r]], i, in_sync, k, pos, code, st, last_seq, kind_of, fixed,
                                    minlen, fast, counted, seq_off, crc_table)
        if stop == SLOW:
            return r, i, in_sync, stop, k
        done[r] = k
        stops[r] = i
        r += 1
    return r, i, in_sync, END, k


class Decoder(BatchMixin, codec.Decoder):
    """The IMU-440 decoder, fastest fed whole; the same frames and statistics as ``codec.Decoder``."""

    COUNTERS = COUNTERS
    MIN_PACKET = 7

    def __init__(self, baud: int | None = None, bare_ping: bool = False) -> None:
        super().__init__(baud, bare_ping)
        self._batch_ok = not bare_ping
        self._seq_state = np.full(len(codec.COUNTED), -1, np.int64)

    def _kernel(self, arr: np.ndarray, i: int, in_sync: bool, k: int) -> tuple[int, bool, int, int]:
        st = self._seq_state
        for ci, kind in enumerate(codec.COUNTED):
            st[ci] = self._last_seq.get(kind, -1)
        i, in_sync, stop, k = _scan(arr, i, in_sync, k, self._pos, self._code, self._st, st, _KIND_OF,
                                    _FIXED, _MINLEN, _FAST, _COUNTED, _SEQ_OFF, _CRC)
        for ci, kind in enumerate(codec.COUNTED):
            if st[ci] >= 0:
                self._last_seq[kind] = int(st[ci])
        return int(i), bool(in_sync), int(stop), int(k)

    def _kernel_reads(self, arr: np.ndarray, ends: np.ndarray, r: int, i: int, in_sync: bool, k: int,
                      done: np.ndarray, stops: np.ndarray) -> tuple[int, int, bool, int, int]:
        st = self._seq_state
        for ci, kind in enumerate(codec.COUNTED):
            st[ci] = self._last_seq.get(kind, -1)
        r, i, in_sync, stop, k = _scan_reads(arr, ends, r, i, in_sync, k, done, stops, self._pos, self._code,
                                             self._st, st, _KIND_OF, _FIXED, _MINLEN, _FAST, _COUNTED,
                                             _SEQ_OFF, _CRC)
        for ci, kind in enumerate(codec.COUNTED):
            if st[ci] >= 0:
                self._last_seq[kind] = int(st[ci])
        return int(r), int(i), bool(in_sync), int(stop), int(k)

    def _build(self, arr: np.ndarray, pos: np.ndarray, code: np.ndarray) -> list[Frame]:
        times = self._times(pos)
        kinds = np.unique(code)
        if len(kinds) == 1:
            return _columns(int(kinds[0])).frames(gather(arr, pos + 5, _columns(int(kinds[0])).size), times)
        out: list[Frame | None] = [None] * len(pos)
        for c in kinds.tolist():
            sel = np.flatnonzero(code == c)
            cols = _columns(c)
            t_sel = [times[s] for s in sel.tolist()]
            for s, f in zip(sel.tolist(), cols.frames(gather(arr, pos[sel] + 5, cols.size), t_sel),
                            strict=True):
                out[s] = f
        return out  # type: ignore[return-value]


    def _build_columns(self, arr: np.ndarray, pos: np.ndarray, code: np.ndarray) -> Columns:
        groups: list[Group] = []
        group = np.full(len(pos), -1, np.int16)
        row = np.zeros(len(pos), np.int64)
        frames: list[Frame] = []
        times = self._time_array(pos)
        for c in np.unique(code).tolist():
            sel = np.flatnonzero(code == c)
            cols = _columns(c)
            g = cols.group(gather(arr, pos[sel] + 5, cols.size))
            if g is None:  # kept as frames
                group[sel] = -1
                row[sel] = np.arange(len(frames), len(frames) + len(sel))
                frames += cols.frames(gather(arr, pos[sel] + 5, cols.size),
                                      [None if v != v else v for v in times[sel].tolist()])
                continue
            group[sel] = len(groups)
            row[sel] = np.arange(len(sel))
            groups.append(g)
        return Columns(times, group, row, groups, frames)


_COLUMNS: dict[int, TableColumns] = {}


def _columns(c: int) -> TableColumns:
    cols = _COLUMNS.get(c)
    if cols is None:
        m = MESSAGES[c]
        cols = _COLUMNS[c] = TableColumns(codec.CODEC, m.kind)
    return cols
