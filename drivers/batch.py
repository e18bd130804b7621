"""Whole-input decoding: the streaming decoders' results, bit for bit, for big pieces at once.

A batch decoder is its device's streaming decoder with a faster ``feed``. A numba kernel walks the buffer
exactly as ``StreamDecoder.feed`` does (skip a line end when in sync, find a start, try a packet there,
drop one byte and rescan after any failure) and decides every packet it can: the common ones, which it
checks (checksum, length, fields) and records as (position, kind) for the frames to be built column-wise
afterwards, and garbage, which it discards and counts. Where the kernel meets a start it does not
decide (a rare message, a sentence spelled unusually, anything it cannot be sure of), it stops there
and the streaming decoder's own ``_read`` takes that one step; the kernel then goes on after it. So the
two paths share every rule that is not written out in a kernel, and where one is, the property tests
(``tests/test_batch_decode*.py``) hold the kernel to the streaming result: same frames, same statistics,
same first-byte times, over random splits, corruptions and garbage.

Everything a ``StreamDecoder`` keeps (buffer, chunk times, statistics, ``finish``) is the same object,
so a batch decoder can be fed like a streaming one, in pieces of any size; it is fastest fed whole.
"""

from __future__ import annotations

import dataclasses
import gc
from collections import deque
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from itertools import repeat
from typing import Any

import numpy as np

from drivers.binary import TableCodec
from drivers.frames import Frame
from drivers.stream import BAD, NEED_MORE, StreamDecoder

# What a kernel says when it returns.
END = 0  # it walked to the end of the buffer
MORE = 1  # a packet may start at the returned index but its bytes have not all arrived
SLOW = 2  # a start at the returned index that the streaming ``_read`` must decide

# Slots of the statistics array every kernel adds to.
ST_DISCARDED, ST_RESYNCS, ST_CHECKSUM, ST_UNKNOWN = 0, 1, 2, 3
N_COMMON = 4


class BatchMixin:
    """``feed`` through a kernel, for a subclass of a device's ``StreamDecoder`` (put this class first).

    The device provides ``_kernel(arr, i, in_sync, k) -> (i, in_sync, stop, k)`` that fills
    ``self._pos`` / ``self._code`` from slot ``k`` on, adds to ``self._st`` (``ST_*`` slots, then the
    device's ``COUNTERS`` in order), and ``_build(arr, pos, code) -> frames`` for the recorded items.
    ``_batch_ok`` False (options the kernel does not cover) makes ``feed`` the streaming one.
    """

    COUNTERS: Sequence[str] = ()  # the device's own counters, in the slots after the common ones
    MIN_PACKET = 1  # the shortest packet the kernel records: bounds the items a buffer can hold
    _batch_ok = True

    def feed(self: Any, data: bytes, t_rx: float | None = None, t_end: float | None = None) -> list[Frame]:
        if not self._batch_ok:
            return StreamDecoder.feed(self, data, t_rx, t_end)
        fast, slow = self._walk(data, t_rx, t_end, self._build)
        return _merge(fast or [], slow)

    def feed_columns(self: Any, data: bytes, t_rx: float | None = None, t_end: float | None = None
                     ) -> Columns:
        """``feed``'s frames as columns: the same frames, in the same order, the common ones as
        ``Group`` columns of field values (no frame objects), the others as frames."""
        if not self._batch_ok:
            return Columns.of_frames(StreamDecoder.feed(self, data, t_rx, t_end))
        fast, slow = self._walk(data, t_rx, t_end, self._build_columns)
        return (fast or Columns.of_frames([])).with_frames(slow)

    def feed_reads(self: Any, data: bytes, ends: np.ndarray, t_rx: np.ndarray, t_end: np.ndarray
                   ) -> tuple[Columns, np.ndarray]:
        """Many reads at once, each taken as ``feed`` of it alone would take it: ``data`` is their bytes
        joined, read r ending at ``ends[r]``, its first byte at ``t_rx[r]``, delivered by ``t_end[r]``
        (NaN: not known). Returns the frames that ``feed`` of each read in turn gives, all of them in
        order as columns, and per read how many of them had come once it was fed (``done[r]``: read r
        completed frames ``done[r - 1]`` to ``done[r]``).

        The kernel walks the joined buffer read by read, stopping at each read's end as the streaming
        decoder stops at the end of what it was given, so every decision is taken with the bytes the
        streaming decoder had when it took it; the streaming ``_read`` is handed the very buffer the
        streaming decoder would hold at that moment."""
        ends = np.asarray(ends, np.int64)
        n_reads = len(ends)
        if not self._batch_ok or not hasattr(self, "_kernel_reads"):
            return _reads_one_by_one(self, data, ends, t_rx, t_end)
        done = np.zeros(n_reads, np.int64)
        if not n_reads:
            return Columns.of_frames([]), done
        self._add_chunks(ends, np.asarray(t_rx, np.float64), np.asarray(t_end, np.float64))
        buf0 = len(self._buf)
        self._buf += data
        buf = self._buf
        if not buf:
            return Columns.of_frames([]), done
        arr = self._start_walk(buf)
        stops = np.zeros(n_reads, np.int64)  # where the walk stood at the end of each read
        at = ends + buf0  # each read's end in the buffer
        slow: list[tuple[int, Frame]] = []
        slow_reads: list[int] = []
        r, i, k = 0, 0, 0
        in_sync = self._in_sync
        while r < n_reads:
            r, i, in_sync, stop, k = self._kernel_reads(arr, at, r, i, in_sync, k, done, stops)
            if stop != SLOW:
                break
            lo = int(stops[r - 1]) if r else 0  # the streaming decoder's buffer starts here
            took, frame, in_sync = self._slow_step(buf[lo:int(at[r])], i - lo, self._time_at(i), in_sync)
            if not took:  # this read ends here; the next one goes on from the same byte
                done[r], stops[r] = k, i
                r += 1
            i += took
            if frame is not None:
                slow.append((k, frame))
                slow_reads.append(r)
        self._in_sync = in_sync
        self._settle()
        with no_gc():
            fast = self._build_columns(arr, self._pos[:k], self._code[:k]) if k else None
        del arr
        cols = (fast or Columns.of_frames([])).with_frames(slow)
        self.stats.frames += len(cols)
        if slow_reads:
            done += np.searchsorted(np.asarray(slow_reads, np.int64), np.arange(n_reads), side="right")
        self._buf = buf[i:]  # a new buffer, as in _walk
        if i:
            self._base += i
            self._prune_chunks()
        return cols, done

    def _add_chunks(self: Any, ends: np.ndarray, t_rx: np.ndarray, t_end: np.ndarray) -> None:
        """``_add_chunk`` of each read (its bytes ending at ``ends``), the same offsets and times."""
        starts = np.concatenate([np.zeros(1, np.int64), ends[:-1]])
        lens = ends - starts
        given = np.flatnonzero(lens > 0)  # an empty read adds no chunk
        lens, tr, te = lens[given], t_rx[given], t_end[given]
        bt = np.full(len(given), self._byte_time)
        with np.errstate(invalid="ignore"):
            squeeze = ~np.isnan(te) & ~np.isnan(tr) & (tr + lens * self._byte_time > te)
        bt[squeeze] = np.maximum(te[squeeze] - tr[squeeze], 0.0) / lens[squeeze]
        self._chunk_off += (starts[given] + (self._base + len(self._buf))).tolist()
        self._chunk_t += [None if v != v else v for v in tr.tolist()]
        self._chunk_bt += bt.tolist()
        self.stats.bytes_in += int(lens.sum())

    def _walk(self: Any, data: bytes, t_rx: float | None, t_end: float | None, build: Any
              ) -> tuple[Any, list[tuple[int, Frame]]]:
        """The kernel over the buffer with ``data`` added: ``build(arr, pos, code)`` of the items it
        recorded (None when there were none), and (items before it, frame) of each step the streaming
        ``_read`` took."""
        self._add_chunk(data, t_rx, t_end)
        buf = self._buf
        if not buf:
            return None, []
        arr = self._start_walk(buf)
        slow: list[tuple[int, Frame]] = []  # (fast items before it, frame) of each step taken slowly
        i, k = 0, 0
        in_sync = self._in_sync
        while True:
            i, in_sync, stop, k = self._kernel(arr, i, in_sync, k)
            if stop != SLOW:
                break
            took, frame, in_sync = self._slow_step(buf, i, self._time_at(i), in_sync)
            if not took:
                break
            i += took
            if frame is not None:
                slow.append((k, frame))
        self._in_sync = in_sync
        self._settle()
        with no_gc():
            fast = build(arr, self._pos[:k], self._code[:k]) if k else None
        del arr
        self.stats.frames += (0 if fast is None else len(fast)) + len(slow)
        # What is left goes into a new buffer rather than this one being resized: a view of it can
        # outlive the call (a compiler's traceback that only the cyclic collector frees can hold the
        # kernel's arguments), and a bytearray with a view cannot change size (BufferError, seen once
        # in a Dask worker on a fresh machine). The rest is at most a packet's bytes.
        self._buf = buf[i:]
        if i:
            self._base += i
            self._prune_chunks()
        return fast, slow

    def _slow_step(self: Any, buf: bytearray, j: int, t: float | None, in_sync: bool
                   ) -> tuple[int, Frame | None, bool]:
        """The streaming ``_read`` at ``buf[j]`` (first byte at ``t``) where a kernel stopped, with the
        streaming decoder's bookkeeping: (bytes it took, 0 when it waits for more; the frame it gave or
        None; whether the decoder is in sync after it)."""
        self._in_sync = in_sync
        self._settle()
        n, frame = self._read(buf, j, t)
        if n == NEED_MORE:
            return 0, None, self._in_sync
        if n == BAD:
            self._discard(1)
            return 1, None, self._in_sync
        self._in_sync = True
        return n, frame, True

    def _start_walk(self: Any, buf: bytearray) -> np.ndarray:
        """The kernel's view of ``buf``, with room for all it can record there."""
        arr = np.frombuffer(buf, dtype=np.uint8)
        cap = len(buf) // self.MIN_PACKET + 2
        self._pos = np.empty(cap, np.int64)
        self._code = np.empty(cap, np.int64)
        self._alloc(cap)
        self._st = np.zeros(N_COMMON + len(self.COUNTERS), np.int64)
        return arr

    def _build_columns(self: Any, arr: np.ndarray, pos: np.ndarray, code: np.ndarray) -> Columns:
        """``_build``'s frames as columns; a device whose frames are few keeps them as frames."""
        return Columns.of_frames(self._build(arr, pos, code))

    def _alloc(self, cap: int) -> None:
        """Room for what a device's kernel records beside position and code (``cap`` items)."""

    def _settle(self: Any) -> None:
        """Move what the kernel counted into ``self.stats`` (before a streaming step, and at the end)."""
        st = self._st
        if not st.any():
            return
        s = self.stats
        s.bytes_discarded += int(st[ST_DISCARDED])
        s.resyncs += int(st[ST_RESYNCS])
        s.checksum_errors += int(st[ST_CHECKSUM])
        s.unknown_messages += int(st[ST_UNKNOWN])
        for name, n in zip(self.COUNTERS, st[N_COMMON:].tolist(), strict=True):
            if n:
                s.count(name, n)
        st[:] = 0

    def _times(self: Any, pos: np.ndarray) -> list[float | None]:
        """``_time_at`` of each buffer index in ``pos``, as the streaming decoder computes it."""
        ts = self._chunk_t
        if all(t is None for t in ts):
            return [None] * len(pos)
        if any(t is None for t in ts):
            return [self._time_at(p) for p in pos.tolist()]
        out: list[float | None] = self._time_array(pos).tolist()
        return out

    def _time_array(self: Any, pos: np.ndarray) -> np.ndarray:
        """``_times`` as float64, NaN for None."""
        ts = self._chunk_t
        if any(t is None for t in ts):
            return np.array([np.nan if t is None else t for t in self._times(pos)], np.float64)
        off = pos + self._base
        co = np.asarray(self._chunk_off, dtype=np.int64)
        c = np.searchsorted(co, off, side="right") - 1
        t0 = np.asarray(ts, dtype=np.float64)[c]
        bt = np.asarray(self._chunk_bt, dtype=np.float64)[c]
        return t0 + (off - co[c]).astype(np.float64) * bt


def _reads_one_by_one(dec: Any, data: bytes, ends: np.ndarray, t_rx: np.ndarray, t_end: np.ndarray
                      ) -> tuple[Columns, np.ndarray]:
    """``feed_reads`` by ``feed`` of each read in turn (a decoder without ``_kernel_reads``, or with
    options no kernel covers)."""
    frames: list[Frame] = []
    done = np.zeros(len(ends), np.int64)
    a = 0
    for r, (b, t, te) in enumerate(zip(ends.tolist(), np.asarray(t_rx, np.float64).tolist(),
                                       np.asarray(t_end, np.float64).tolist(), strict=True)):
        frames += dec.feed(data[a:b], None if t != t else t, None if te != te else te)
        done[r] = len(frames)
        a = b
    return Columns.of_frames(frames), done


def _merge(fast: list[Frame], slow: list[tuple[int, Frame]]) -> list[Frame]:
    if not slow:
        return fast
    out: list[Frame] = []
    prev = 0
    for k, f in slow:
        out += fast[prev:k]
        out.append(f)
        prev = k
    out += fast[prev:]
    return out


# -- frames as columns ----------------------------------------------------------------------------------
@dataclasses.dataclass
class Group:
    """Frames of one class, device and kind as columns: ``columns`` per field an array of n values
    (n x 3 for a vector); fields not there take their default. ``unset`` names the columns where NaN
    stands for a field the frame leaves None. A group whose frames hold more than plain field values
    (a device's ``extra``, a mode named from codes) has ``make(group, rows, times)`` build them; its
    columns then also hold what ``make`` needs, under names that are no field."""

    cls: type
    device: str
    kind: str
    n: int
    columns: dict[str, np.ndarray]
    unset: frozenset[str] = frozenset()
    make: Any = None

    def frames(self, rows: np.ndarray, times: Sequence[float | None]) -> list[Frame]:
        """The frames of ``rows``, first-byte times ``times``: the ones the decoder's ``feed`` gives."""
        if self.make is not None:
            out: list[Frame] = self.make(self, rows, times)
            return out
        attrs: dict[str, Any] = {"device": repeat(self.device), "kind": repeat(self.kind), "t": times}
        for key, col in self.columns.items():
            values = col[rows].tolist()
            attrs[key] = list(map(tuple, values)) if col.ndim == 2 else values
        return build_frames(self.cls, len(rows), attrs)


@dataclasses.dataclass
class Columns:
    """The frames of one ``feed``, in order, as columns: frame j has first-byte time ``t[j]`` (NaN:
    None) and is row ``row[j]`` of ``groups[group[j]]``, or, where ``group[j]`` is -1,
    ``frames[row[j]]``."""

    t: np.ndarray
    group: np.ndarray
    row: np.ndarray
    groups: list[Group]
    frames: list[Frame]

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def of_frames(cls, frames: list[Frame]) -> Columns:
        n = len(frames)
        t = np.array([np.nan if f.t is None else f.t for f in frames], np.float64)
        return cls(t, np.full(n, -1, np.int16), np.arange(n, dtype=np.int64), [], list(frames))

    def with_frames(self, slow: list[tuple[int, Frame]]) -> Columns:
        """These columns with ``slow``'s frames (each before the item it counts) put in their places."""
        if not slow:
            return self
        ks = np.array([k for k, _ in slow], np.int64)
        at = ks + np.arange(len(ks))  # where each goes among all
        n = len(self.t) + len(slow)
        keep = np.ones(n, np.bool_)
        keep[at] = False
        t = np.empty(n, np.float64)
        group = np.empty(n, np.int16)
        row = np.empty(n, np.int64)
        t[keep], group[keep], row[keep] = self.t, self.group, self.row
        t[at] = [np.nan if f.t is None else f.t for _, f in slow]
        group[at] = -1
        row[at] = np.arange(len(self.frames), len(self.frames) + len(slow))
        return Columns(t, group, row, self.groups, self.frames + [f for _, f in slow])

    def take(self, start: int) -> Columns:
        """Frames ``start`` to the end (only the groups they use kept, shared, not copied)."""
        group, row = self.group[start:].copy(), self.row[start:].copy()
        groups: list[Group] = []
        for g in np.unique(group[group >= 0]).tolist():
            group[self.group[start:] == g] = len(groups)
            groups.append(self.groups[g])
        objects = np.flatnonzero(group < 0)
        frames = [self.frames[r] for r in row[objects].tolist()]
        row[objects] = np.arange(len(objects))
        return Columns(self.t[start:].copy(), group, row, groups, frames)

    def __add__(self, other: Columns) -> Columns:
        """These frames, then ``other``'s."""
        if not len(self):
            return other
        shift = len(self.groups)
        objects = other.group < 0
        group = np.where(objects, other.group, other.group + shift).astype(np.int16)
        row = np.where(objects, other.row + len(self.frames), other.row)
        return Columns(np.concatenate([self.t, other.t]), np.concatenate([self.group, group]),
                       np.concatenate([self.row, row]), self.groups + other.groups,
                       self.frames + other.frames)

    def objects_except(self, kept: tuple[type, ...]) -> Columns:
        """These frames with the groups of classes other than ``kept`` turned into frame objects."""
        if all(issubclass(g.cls, kept) for g in self.groups):
            return self
        objects = self.group < 0
        turned = np.zeros(len(self.groups), np.bool_)
        turned[[k for k, g in enumerate(self.groups) if not issubclass(g.cls, kept)]] = True
        objects |= (self.group >= 0) & turned[np.maximum(self.group, 0)]
        out: list[Frame | None] = [None] * len(self.t)
        for j in np.flatnonzero(self.group < 0).tolist():
            out[j] = self.frames[int(self.row[j])]
        for g in np.flatnonzero(turned).tolist():
            sel = np.flatnonzero(self.group == g)
            times = [None if v != v else v for v in self.t[sel].tolist()]
            for j, f in zip(sel.tolist(), self.groups[g].frames(self.row[sel], times), strict=True):
                out[j] = f
        where = np.flatnonzero(objects)
        group = np.where(objects, -1, self.group).astype(np.int16)
        row = self.row.copy()
        row[where] = np.arange(len(where))
        keep = [g for g in range(len(self.groups)) if not turned[g]]
        renumber = np.full(len(self.groups), -1, np.int16)
        renumber[keep] = np.arange(len(keep))
        group[~objects] = renumber[self.group[~objects]]
        frames: list[Frame] = [out[j] for j in where.tolist()]  # type: ignore[misc]  # every one set above
        return Columns(self.t, group, row, [self.groups[g] for g in keep], frames)

    def frame(self, j: int) -> Frame:
        """Frame j as an object (as ``feed`` gives it)."""
        g, r = int(self.group[j]), int(self.row[j])
        if g < 0:
            return self.frames[r]
        t = None if self.t[j] != self.t[j] else float(self.t[j])
        return self.groups[g].frames(np.array([r]), [t])[0]

    def as_frames(self) -> list[Frame]:
        out: list[Frame | None] = [None] * len(self.t)
        for j in np.flatnonzero(self.group < 0).tolist():
            out[j] = self.frames[int(self.row[j])]
        for g, grp in enumerate(self.groups):
            sel = np.flatnonzero(self.group == g)
            times = [None if v != v else v for v in self.t[sel].tolist()]
            for j, f in zip(sel.tolist(), grp.frames(self.row[sel], times), strict=True):
                out[j] = f
        return out  # type: ignore[return-value]


# -- building frames of table messages column-wise -----------------------------------------------------------
_NP = {"B": "u1", "b": "i1", "H": "u2", "h": "i2", "I": "u4", "i": "i4", "f": "f4", "d": "f8"}


def table_dtype(fmt: str) -> np.dtype | None:
    """The numpy record of a ``struct`` format of single-value codes (None if it has others)."""
    order = ">" if fmt[0] in ">!" else "<"
    names, formats = [], []
    for n, ch in enumerate(fmt[1:]):
        if ch == "x":
            names.append(f"pad{n}")
            formats.append("V1")
        elif ch in _NP:
            names.append(f"f{n}")
            formats.append(order + _NP[ch])
        else:
            return None
    return np.dtype({"names": names, "formats": formats})


class TableColumns:
    """Frames of one fixed-layout table message from many payloads at once: what ``TableCodec.decode``
    gives for each (the same values, the same frame), for messages without a variable tail or a
    mapping of fields (those stay with ``decode``)."""

    def __init__(self, codec: TableCodec, kind: str) -> None:
        plan = codec._plans[kind]
        if plan.message.decode_extra is not None or plan.mapping_attr is not None:
            raise ValueError(f"{kind}: not a fixed layout")
        dtype = table_dtype(plan.struct.format)
        if dtype is None:
            raise ValueError(f"{kind}: a field numpy cannot hold as one value")
        self.device, self.kind, self.size, self.dtype = codec.device, kind, plan.struct.size, dtype
        self.cls = plan.message.frame
        value_names = [n for n in dtype.names or () if not n.startswith("pad")]
        self.rows = list(zip(value_names, plan.rows, strict=True))

    def group(self, payloads: np.ndarray) -> Group | None:
        """The messages of ``payloads`` as columns (None: a vector with a component not sent)."""
        rec = np.ascontiguousarray(payloads).view(self.dtype).reshape(-1)
        columns: dict[str, np.ndarray] = {}
        vectors: dict[str, list[Any]] = {}
        for name, (key, idx, scale, offset, _is_attr) in self.rows:
            if key is None:
                continue
            col = rec[name]
            v = col.astype(col.dtype.newbyteorder("=")) if scale == 1.0 and not offset else (
                col.astype(np.float64) * scale + offset)
            if idx is not None:
                vectors.setdefault(key, [None, None, None])[idx] = v
            else:
                columns[key] = v
        for key, vec in vectors.items():
            if any(c is None for c in vec):
                return None
            columns[key] = np.stack(vec, axis=1)
        return Group(self.cls, self.device, self.kind, len(rec), columns)

    def frames(self, payloads: np.ndarray, times: list[float | None]) -> list[Frame]:
        """``payloads``: one row of ``size`` bytes a message."""
        rec = np.ascontiguousarray(payloads).view(self.dtype).reshape(-1)
        attrs: dict[str, Any] = {"device": repeat(self.device), "kind": repeat(self.kind), "t": times}
        vectors: dict[str, list[Any]] = {}
        for name, (key, idx, scale, offset, _is_attr) in self.rows:
            if key is None:
                continue
            col = rec[name]
            if scale == 1.0 and not offset:
                v = col.tolist()
            else:
                v = (col.astype(np.float64) * scale + offset).tolist()
            if idx is not None:
                vectors.setdefault(key, [None, None, None])[idx] = v
            else:
                attrs[key] = v
        n = len(rec)
        for key, vec in vectors.items():
            attrs[key] = list(zip(*[c if c is not None else repeat(None) for c in vec], strict=False))
        return build_frames(self.cls, n, attrs)


def build_frames(cls: type, n: int, columns: dict[str, Any]) -> list[Any]:
    """``n`` frames of the frozen slotted dataclass ``cls``, each field from its column in ``columns``
    (an iterable of n values; a field without one takes its default): the objects ``cls(...)`` would
    make, built a field at a time through the slots' descriptors (several times faster than ``n``
    ``__init__`` calls, which set each field through ``object.__setattr__``)."""
    with no_gc():
        objs: list[Any] = list(map(object.__new__, repeat(cls, n)))
        for f in dataclasses.fields(cls):
            col = columns.get(f.name)
            if col is None:
                if f.default is not dataclasses.MISSING:
                    col = repeat(f.default)
                elif f.default_factory is not dataclasses.MISSING:
                    col = [f.default_factory() for _ in range(n)]
                else:
                    raise ValueError(f"{cls.__name__}.{f.name} has no value and no default")
            deque(map(getattr(cls, f.name).__set__, objs, col), 0)
    return objs


@contextmanager
def no_gc() -> Iterator[None]:
    """The cyclic garbage collector off while many new objects are made: each batch of allocations
    would otherwise start a collection that walks all of them, again and again. Frames hold no cycles."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def gather(arr: np.ndarray, start: np.ndarray, size: int) -> np.ndarray:
    """Rows of ``size`` bytes of ``arr`` from each index in ``start`` (a copy; every row must fit)."""
    windows = np.lib.stride_tricks.as_strided(arr, shape=(len(arr) - size + 1, size), strides=(1, 1),
                                              writeable=False)
    return windows[start]
