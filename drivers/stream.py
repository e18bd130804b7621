"""The incremental decoder every device shares: buffering, resync, timestamps and statistics.

A device decoder says where a packet may start (``_find_start``) and tries to read one packet there
(``_read``). This class does the rest: it keeps partial packets across ``feed`` calls of any size, drops
one byte and rescans after any failure (so a packet that starts inside a corrupted one is still found),
stamps each frame with the arrival time of its first byte, and counts what it sees.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from typing import Any

from drivers.frames import Frame


@dataclass
class DecoderStats:
    """What a decoder has seen. ``counters`` holds the device's own (sequence gaps, wraps, ...)."""

    bytes_in: int = 0
    frames: int = 0
    checksum_errors: int = 0
    resyncs: int = 0
    bytes_discarded: int = 0
    unknown_messages: int = 0
    counters: dict[str, int] = field(default_factory=dict)

    def count(self, name: str, n: int = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + n

    def as_dict(self) -> dict[str, Any]:
        d = {k: getattr(self, k) for k in ("bytes_in", "frames", "checksum_errors", "resyncs",
                                           "bytes_discarded", "unknown_messages")}
        d.update(sorted(self.counters.items()))
        return d


# Results of ``_read`` other than a packet length.
NEED_MORE = 0  # a packet may start here but its bytes have not all arrived
BAD = -1  # no valid packet starts here: drop one byte and rescan


class StreamDecoder:
    """Base of the device decoders. Subclasses set ``device`` and implement ``_find_start``/``_read``.

    ``baud`` (8N1, 10 bits a byte) spreads the arrival times of the bytes of one read, so a frame that
    starts in the middle of a read is stamped when its first byte arrived, not when the read began. When
    the read's delivery time is known (``feed``'s ``t_end``), the spread ends by then: bytes that came
    faster than the baud are spread evenly over the time from the first byte to the delivery instead.
    """

    device = ""
    skips_line_ends = False  # line-oriented protocols: a CR/LF after a good sentence is not garbage

    def __init__(self, baud: int | None = None) -> None:
        self.baud = baud
        self._byte_time = 10.0 / baud if baud else 0.0
        self._buf = bytearray()
        self._base = 0  # stream offset of self._buf[0]
        self._chunk_off: list[int] = []  # stream offset where each fed chunk began ...
        self._chunk_t: list[float | None] = []  # ... the arrival time of its first byte ...
        self._chunk_bt: list[float] = []  # ... and the time from one of its bytes to the next (s)
        self._in_sync = True
        self.stats = DecoderStats()

    # -- to be provided by each device -------------------------------------------------------------
    def _find_start(self, buf: bytearray, i: int) -> int:
        """Index >= i where a packet may start, or -1. May return len(buf)-k to keep a partial sync."""
        raise NotImplementedError

    def _read(self, buf: bytearray, i: int, t: float | None) -> tuple[int, Frame | None]:
        """Try one packet at ``buf[i]``: (length, frame or None to skip it), (NEED_MORE, None) or
        (BAD, None). Count checksum failures and unknown messages in ``self.stats``."""
        raise NotImplementedError

    # -- shared machinery ----------------------------------------------------------------------------
    def feed(self, data: bytes, t_rx: float | None = None, t_end: float | None = None) -> list[Frame]:
        """Add bytes that arrived (first byte at gateway time ``t_rx`` s, all of them delivered by
        ``t_end`` s when given); return the frames completed."""
        self._add_chunk(data, t_rx, t_end)
        buf = self._buf
        frames: list[Frame] = []
        i = 0
        n_buf = len(buf)
        while i < n_buf:
            if self.skips_line_ends and self._in_sync and buf[i] in (0x0D, 0x0A):
                i += 1
                continue
            j = self._find_start(buf, i)
            if j < 0:
                self._discard(n_buf - i)
                i = n_buf
                break
            if j > i:
                self._discard(j - i)
                i = j
                if i >= n_buf:
                    break
            n, frame = self._read(buf, i, self._time_at(i))
            if n == NEED_MORE:
                break
            if n == BAD:
                self._discard(1)
                i += 1
                continue
            self._in_sync = True
            i += n
            if frame is not None:
                frames.append(frame)
                self.stats.frames += 1
        if i:
            del buf[:i]
            self._base += i
            self._prune_chunks()
        return frames

    def finish(self) -> list[Frame]:
        """End of stream: a packet that is waiting for bytes that will never come is dropped one byte at
        a time, so any whole packet inside it (a false start's claimed length can cover real packets)
        is still found; what remains is counted as discarded."""
        frames: list[Frame] = []
        while self._buf:
            self._discard(1)
            del self._buf[:1]
            self._base += 1
            frames += self.feed(b"")
        self._prune_chunks()
        return frames

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a packet."""
        return len(self._buf)

    @property
    def pending_since(self) -> float | None:
        """Arrival time of the first byte held (None when nothing is held or the input had no times):
        every frame still to come from the bytes fed so far starts no earlier."""
        return self._time_at(0) if self._buf else None

    def _add_chunk(self, data: bytes, t_rx: float | None, t_end: float | None) -> None:
        """Append a read to the buffer with its timing: first byte at ``t_rx``, one byte time apart,
        squeezed so that the last byte is not later than ``t_end`` when that is given."""
        if not data:
            return
        byte_time = self._byte_time
        if t_end is not None and t_rx is not None and t_rx + len(data) * byte_time > t_end:
            byte_time = max(t_end - t_rx, 0.0) / len(data)
        self._chunk_off.append(self._base + len(self._buf))
        self._chunk_t.append(t_rx)
        self._chunk_bt.append(byte_time)
        self._buf += data
        self.stats.bytes_in += len(data)

    def _discard(self, n: int) -> None:
        if self._in_sync:
            self.stats.resyncs += 1
            self._in_sync = False
        self.stats.bytes_discarded += n

    def _time_at(self, i: int) -> float | None:
        off = self._base + i
        k = bisect.bisect_right(self._chunk_off, off) - 1
        t = self._chunk_t[k]
        if t is None:
            return None
        return t + (off - self._chunk_off[k]) * self._chunk_bt[k]

    def _prune_chunks(self) -> None:
        k = bisect.bisect_right(self._chunk_off, self._base) - 1
        if k > 0:
            del self._chunk_off[:k]
            del self._chunk_t[:k]
            del self._chunk_bt[:k]
