"""Raw byte dumps of one device (no times): split into messages, one a frame, and timed.

Times of a raw dump (``Retimer``), from the device's own time tags and its baud (8N1, 10 bits a byte), as
the registry's ``dump_timing`` says: by a packet counter at a rate (the IMU-440's S1/S2 counter, 100 Hz
at the rig's settings), by the UTC of its fixes (the Superstar II), by a rate (the KVH's headings, 10 Hz),
or, with none, by the byte offset at the baud. Frames without a tag sit after
the previous one by their byte distance at the baud. A message cannot start before the one before it
has gone down the line, so a time earlier than that is raised to it (counted as ``clamped``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers import registry
from drivers.clock import counter_step
from drivers.frames import Frame, GpsFrame
from tools.capture.dumps import InputError

CHUNK = 1 << 16
OFFSET_BAUD = 10  # a decoder at 10 baud (10 bits a byte) fed t_rx = 0 stamps each frame with its byte offset


def first_utc(path: Path, device: str, baud: int) -> float | None:
    """POSIX time (s) at which the first byte of a GPS dump arrived, from its first fix's UTC and
    the bytes before it at the baud (None when no fix in the dump has a date)."""
    dec = registry.get(device).batch_decoder(OFFSET_BAUD)
    with open(path, "rb") as f:
        offset = 0
        while chunk := f.read(CHUNK):
            for fr in dec.feed(chunk, float(offset)):
                if isinstance(fr, GpsFrame) and fr.utc is not None:
                    return fr.utc - fr.t * 10.0 / baud
            offset += len(chunk)
    return None


@dataclass
class Placement:
    """How a raw dump's times were made, for the capture's metadata."""

    method: str
    frames: int = 0
    tagged: int = 0
    clamped: int = 0
    counter_resets: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {"method": self.method, "frames": self.frames, "tagged": self.tagged, "clamped": self.clamped,
                "counter_resets": self.counter_resets}


class Retimer:
    """Split one device's raw dump into messages (one per frame, starting at its first byte; bytes no
    frame claims stay with the frame before them) and give each a time on the capture clock (s).

    ``t_start``: the time of the dump's first byte where no absolute time tag places it;
    ``utc_origin``: POSIX time (s) of t = 0 on the capture clock, for UTC tags; ``rate`` (Hz): the packet
    counter's rate or the frames' rate, for a device timed by either (default the registry's: the rig's
    settings; a KVH by the baud alone would run 2.5x fast, its line being 40 % busy).
    """

    def __init__(self, device: str, baud: int, t_start: float = 0.0, utc_origin: float | None = None,
                 rate: float | None = None) -> None:
        self.device = device
        self.byte_time = 10.0 / baud
        self.t_start = t_start
        self.utc_origin = utc_origin
        dev = registry.get(device)
        timing = dev.dump_timing
        if isinstance(timing, registry.ByUtc) and utc_origin is None:
            timing = None  # nothing to place UTC against
        self.timing = timing
        self.rate = rate if rate is not None else getattr(timing, "rate_hz", None)
        self._frame = dev.frame
        self._decoder = dev.batch_decoder(OFFSET_BAUD)  # the streaming decoder's frames, whole dumps at once
        if isinstance(timing, registry.ByCounter):
            method = (f"{timing.what} at {self.rate:g} Hz, unwrapped at {timing.modulus}; the dump's first "
                      "byte at t = 0; untagged frames by byte offset at the baud")
        elif isinstance(timing, registry.ByUtc):
            method = ("receiver UTC of each fix (the epoch: its bytes leave the receiver a little later); "
                      "untagged messages by byte offset at the baud")
        elif isinstance(timing, registry.ByRate):
            method = (f"one {timing.what} every {1 / self.rate:g} s (the configured output rate: "
                      f"{timing.why}); the dump's first byte at t = 0; other lines by byte offset at the "
                      "baud")
        else:
            method = (f"byte offset * 10 / {baud} baud from the dump's first byte (the device sends no time "
                      "tags; a line that was idle between messages makes these times too early)")
        self.placement = Placement(method)
        self._by_baud_only = timing is None
        self._headings = 0  # KVH by rate: sentences so far, the first one's time
        self._first_heading = 0.0
        self._buf = bytearray()
        self._base = 0  # dump offset of self._buf[0]
        self._fed = 0
        self._pending: list[tuple[int, Frame]] = []  # frames before the first time tag
        self._cur: tuple[int, float, list[Frame]] | None = None  # the message being collected
        self._last: tuple[int, float] | None = None  # (offset, t) of the last placed frame
        self._seg: tuple[float, int] | None = None  # IMU counter segment: (t of its first packet, count)
        self._count = 0  # IMU counter, unwrapped
        self._seq: int | None = None
        self._last_utc: float | None = None

    def feed(self, data: bytes) -> list[tuple[float, bytes, list[Frame]]]:
        """Add the next bytes of the dump; return the messages completed: (t, bytes, frames in it)."""
        frames = self._decoder.feed(data, float(self._fed))
        self._fed += len(data)
        self._buf += data
        return self._place(frames)

    def finish(self) -> list[tuple[float, bytes, list[Frame]]]:
        """End of the dump: the rest of the messages."""
        out = self._place(self._decoder.finish())
        if self._pending:  # no tag at all: by the baud from the start
            self.placement.method = f"{self.placement.method}; no time tag found: every frame by byte offset"
            self._last = (0, self.t_start)
            pending, self._pending = self._pending, []
            for o, f in pending:
                out += self._boundary(o, self._baud_from_last(o), f)
        if self._cur is not None:
            o, t, frames = self._cur
            out.append((t, bytes(self._buf[o - self._base:]), frames))
            self._cur = None
        elif self._buf:  # not one frame in it: the bytes are still kept, from the start
            out.append((self.t_start, bytes(self._buf), []))
        self._buf.clear()
        return out

    @property
    def stats(self) -> dict[str, Any]:
        return self._decoder.stats.as_dict()

    # -- placing ----------------------------------------------------------------------------------------
    def _place(self, frames: list[Frame]) -> list[tuple[float, bytes, list[Frame]]]:
        out: list[tuple[float, bytes, list[Frame]]] = []
        for f in frames:
            o = round(f.t)  # the byte offset (OFFSET_BAUD)
            self.placement.frames += 1
            tag = self._tag(o, f)
            if tag is None and self._last is None and not self._by_baud_only:
                self._pending.append((o, f))
                continue
            if tag is not None:
                self.placement.tagged += 1
                if self._pending:  # the untagged frames before the first tag, back from it at the baud
                    pending, self._pending = self._pending, []
                    for po, pf in pending:
                        out += self._boundary(po, tag - (o - po) * self.byte_time, pf)
                t = tag
            elif self._by_baud_only:
                t = self.t_start + o * self.byte_time
            else:
                t = self._baud_from_last(o)
            out += self._boundary(o, t, f)
        return out

    def _baud_from_last(self, o: int) -> float:
        lo, lt = self._last  # type: ignore[misc]
        return lt + (o - lo) * self.byte_time

    def _tag(self, o: int, f: Frame) -> float | None:
        """The frame's time from its own time tag (s, capture clock), or None."""
        timing = self.timing
        seq = getattr(f, "seq", None)
        if isinstance(timing, registry.ByCounter) and isinstance(seq, int):
            step = None if self._seq is None else counter_step(self._seq, seq, timing.modulus)
            if step is None:
                if self._seq is not None:  # went backwards: the unit restarted; a new counter segment
                    self.placement.counter_resets += 1
                t0 = self.t_start + o * self.byte_time if self._last is None else self._baud_from_last(o)
                self._seg, self._count = (t0, 0), 0
            else:
                self._count += step
            self._seq = seq
            t_seg, _ = self._seg  # type: ignore[misc]
            return t_seg + self._count / self.rate  # type: ignore[operator]
        if isinstance(timing, registry.ByUtc) and self.utc_origin is not None and isinstance(f, GpsFrame):
            utc = f.utc
            if utc is None and f.tod is not None and self._last_utc is not None:
                # time of day only (GGA): on the day of the last dated fix, nearest to it
                last = self._last_utc
                day = math.floor(last / 86400.0) * 86400.0
                utc = min((day + k * 86400.0 + f.tod for k in (-1, 0, 1)), key=lambda u: abs(u - last))
            if utc is not None:
                self._last_utc = utc
                return utc - self.utc_origin
        if (isinstance(timing, registry.ByRate) and self.rate and self._frame is not None
                and isinstance(f, self._frame)):
            if not self._headings:
                self._first_heading = self.t_start + o * self.byte_time
            self._headings += 1
            return self._first_heading + (self._headings - 1) / self.rate
        return None

    def _boundary(self, o: int, t: float, f: Frame) -> list[tuple[float, bytes, list[Frame]]]:
        """A frame starts a message at dump offset ``o``: the message before it is complete."""
        out = []
        if self._cur is None:
            if o > self._base:  # bytes before the first frame: their own message, at the baud before it
                out.append((t - (o - self._base) * self.byte_time, bytes(self._buf[:o - self._base]), []))
        else:
            co, ct, cframes = self._cur
            if o == co:
                cframes.append(_stamp(f, ct))
                return out
            earliest = ct + (o - co) * self.byte_time  # the previous message was still on the line
            if t < earliest - 1e-9:
                self.placement.clamped += 1
                t = earliest
            out.append((ct, bytes(self._buf[co - self._base:o - self._base]), cframes))
        del self._buf[:o - self._base]
        self._base = o
        self._cur = (o, t, [_stamp(f, t)])
        self._last = (o, t)
        return out


_T_SLOT: dict[type, Any] = {}


def _stamp(frame: Frame, t: float) -> Frame:
    """``drivers.frames.with_time(frame, t)`` for a frame no one else holds (the retimer's own decoder
    has just made it and nothing has seen it yet): stamped in place through its slot, the frame
    ``dataclasses.replace`` would give, without running ``__init__`` again (most of a dump's retiming)."""
    cls = type(frame)
    put = _T_SLOT.get(cls)
    if put is None:
        put = _T_SLOT[cls] = cls.t.__set__  # type: ignore[union-attr]
    put(frame, t)
    return frame


def chunks(path: Path, progress: Any = None) -> Iterator[bytes]:
    """The bytes of a file in pieces, advancing ``progress`` (a tqdm bar) by each."""
    try:
        with open(path, "rb") as f:
            while chunk := f.read(CHUNK):
                if progress is not None:
                    progress.update(len(chunk))
                yield chunk
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror}") from None
