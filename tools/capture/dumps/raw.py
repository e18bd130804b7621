"""Raw byte dumps of one device (no times): split into messages, one a frame, and timed.

Times of a raw dump (``Retimer``), from the device's own time tags and its baud (8N1, 10 bits a byte), as
the registry's ``dump_timing`` says: by a packet counter at a rate (the IMU-440's S1/S2 counter, 100 Hz
at the rig's settings), by the UTC of its fixes (the Superstar II), by a rate (the KVH's headings, 10 Hz),
or, with none, by the byte offset at the baud. Frames without a tag sit after
the previous one by their byte distance at the baud. A message cannot start before the one before it
has gone down the line, so a time earlier than that is raised to it (counted as ``clamped``).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from drivers import registry
from drivers.batch import Columns
from drivers.frames import Frame, GpsFrame, HeadingFrame, ImuFrame
from tools.capture import _kernels
from tools.capture.dumps import InputError

CHUNK = 1 << 16
# The frames ``CaptureWriter.decoded_columns`` writes from columns (a GPS group's fixes in bulk, its
# no-fix epochs one by one); other groups are handed to it as frame objects, written one by one.
WRITTEN_IN_BULK: tuple[type, ...] = (ImuFrame, HeadingFrame, GpsFrame)
PIECE = 1 << 22  # bytes convert retimes at once (22 minutes of a 100 Hz IMU-440): memory stays bounded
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
        if isinstance(timing, registry.ByCounter):
            self._mode, self._modulus = _kernels.BY_COUNTER, timing.modulus
        else:
            modes = {registry.ByUtc: _kernels.BY_UTC, registry.ByRate: _kernels.BY_RATE}
            self._mode, self._modulus = modes.get(type(timing), _kernels.BY_BAUD), 1
        self._fs = np.zeros(5, np.float64)  # the kernel's state (_kernels.F_*, S_*)
        self._st = np.zeros(14, np.int64)
        self._data = np.empty(0, np.uint8)  # the dump's bytes from the message being collected on
        self._fed = 0
        self._carry: Columns | None = None  # frames of the message being collected, or all before a tag
        self._carry_t = np.empty(0)
        self._carry_placed = 0

    def feed(self, data: bytes) -> list[tuple[float, bytes, list[Frame]]]:
        """Add the next bytes of the dump; return the messages completed: (t, bytes, frames in it)."""
        return self.feed_columns(data).messages()

    def finish(self) -> list[tuple[float, bytes, list[Frame]]]:
        """End of the dump: the rest of the messages."""
        return self.finish_columns().messages()

    def feed_columns(self, data: bytes) -> Placed:
        """``feed``'s messages as columns (no frame objects where the decoder gives columns)."""
        dec = self._decoder
        cols = (dec.feed_columns(data, float(self._fed)) if hasattr(dec, "feed_columns")
                else Columns.of_frames(dec.feed(data, float(self._fed))))
        self._fed += len(data)
        return self._run(np.frombuffer(data, np.uint8), cols, finish=False)

    def finish_columns(self) -> Placed:
        dec = self._decoder
        frames = dec.finish()
        return self._run(np.empty(0, np.uint8), Columns.of_frames(frames), finish=True)

    @property
    def stats(self) -> dict[str, Any]:
        return self._decoder.stats.as_dict()

    def _run(self, data: np.ndarray, cols: Columns, finish: bool) -> Placed:
        k_ = _kernels
        if self._carry is not None:
            cols = self._carry + cols
        j0 = self._carry_placed
        offset = self._fed - len(data) - len(self._data)  # the dump offset of buf[0]
        buf = np.concatenate([self._data, data]) if len(self._data) else data
        n = len(cols)
        o = np.rint(cols.t).astype(np.int64)  # the byte offsets (OFFSET_BAUD)
        has_seq, seq, has_utc, utc, has_tod, tod, rated = self._tags(cols)
        t_out = np.empty(n)
        t_out[:j0] = self._carry_t
        m_start, m_end, m_f0 = (np.empty(n + 1, np.int64) for _ in range(3))
        m_t = np.empty(n + 1)
        m_carried = np.zeros(n + 1, np.bool_)
        fs, st = self._fs.copy(), self._st.copy()
        k, npend, cur_f0, _ = k_.retime(o, has_seq, seq, has_utc, utc, has_tod, tod, rated, self._mode,
                                        self.byte_time, self.t_start,
                                        0.0 if self.utc_origin is None else self.utc_origin,
                                        0.0 if self.rate is None else float(self.rate), self._modulus, fs, st,
                                        j0, finish, t_out, m_start, m_end, m_t, m_f0, m_carried)
        if npend:  # no time tag yet: nothing placed; the frames wait for one (and are counted then)
            self._carry, self._carry_t, self._carry_placed = cols, np.empty(0), 0
            self._data = buf
            self._sync_placement()
            return Placed.empty(buf, offset, cols)
        self._fs, self._st = fs, st
        n_out = cur_f0 if st[k_.S_HAVE_CUR] else n
        starts, ends, times, f0 = m_start[:k], m_end[:k], m_t[:k], m_f0[:k]
        if finish:
            if st[k_.S_HAVE_CUR]:  # the message being collected ends with the dump
                starts, ends = np.append(starts, st[k_.S_CUR_O]), np.append(ends, offset + len(buf))
                times, f0 = np.append(times, fs[k_.F_CUR_T]), np.append(f0, cur_f0)
                n_out = n
            elif len(buf):  # not one frame in it: the bytes are still kept, from the start
                starts, ends = np.append(starts, offset), np.append(ends, offset + len(buf))
                times, f0 = np.append(times, self.t_start), np.append(f0, n)
            if self._mode != k_.BY_BAUD and not st[k_.S_TAGGED] and st[k_.S_FRAMES]:  # placed by the baud
                self.placement.method += "; no time tag found: every frame by byte offset"
        placed = Placed(buf, offset, starts, ends, times, f0, cols.objects_except(WRITTEN_IN_BULK), t_out,
                        n_out)
        keep = int(st[k_.S_BASE]) - offset if not finish else len(buf)
        self._data = buf[keep:].copy() if keep < len(buf) else np.empty(0, np.uint8)
        self._carry = cols.take(n_out) if n_out < n else None
        self._carry_t = t_out[n_out:n].copy()
        self._carry_placed = n - n_out
        self._sync_placement()
        return placed

    def _sync_placement(self) -> None:
        st, k_, p = self._st, _kernels, self.placement
        p.frames, p.tagged, p.clamped, p.counter_resets = (int(st[k_.S_FRAMES]), int(st[k_.S_TAGGED]),
                                                           int(st[k_.S_CLAMPED]), int(st[k_.S_RESETS]))

    def _tags(self, cols: Columns) -> tuple[np.ndarray, ...]:
        """Per frame what its time tag may be: (has a counter, counter, has UTC, UTC, has a time of day,
        time of day, is a frame timed by the rate)."""
        n = len(cols)
        has_seq, seq = np.zeros(n, np.bool_), np.zeros(n, np.int64)
        has_utc, utc = np.zeros(n, np.bool_), np.zeros(n)
        has_tod, tod = np.zeros(n, np.bool_), np.zeros(n)
        rated = np.zeros(n, np.bool_)
        for g, grp in enumerate(cols.groups):
            sel = cols.group == g
            if "seq" in grp.columns:
                col = grp.columns["seq"]
                if col.dtype.kind in "iu":
                    has_seq[sel] = True
                    seq[sel] = col[cols.row[sel]]
            if issubclass(grp.cls, GpsFrame):  # UTC and time of day, NaN where the frame has None
                for name, has, value in (("utc", has_utc, utc), ("tod", has_tod, tod)):
                    if name in grp.columns:
                        v = grp.columns[name][cols.row[sel]].astype(np.float64)
                        given = ~np.isnan(v) if name in grp.unset else np.ones(len(v), np.bool_)
                        has[sel] = given
                        value[sel] = np.where(given, v, 0.0)
            if self._frame is not None and issubclass(grp.cls, self._frame):
                rated[sel] = True
        for r, j in enumerate(np.flatnonzero(cols.group < 0).tolist()):
            f = cols.frames[cols.row[j]] if r >= 0 else None
            s = getattr(f, "seq", None)
            if isinstance(s, int) and -(1 << 63) <= s < 1 << 63:
                has_seq[j], seq[j] = True, s
            if isinstance(f, GpsFrame):
                if f.utc is not None:
                    has_utc[j], utc[j] = True, f.utc
                if f.tod is not None:
                    has_tod[j], tod[j] = True, f.tod
            if self._frame is not None and isinstance(f, self._frame):
                rated[j] = True
        return has_seq, seq, has_utc, utc, has_tod, tod, rated


@dataclass
class Placed:
    """The messages of a dump one feed completed: message k is the dump's bytes ``[starts[k], ends[k])``
    (``data`` holds them from dump offset ``offset``) at ``times[k]``, holding frames ``f0[k]`` up to
    the next one's (the last: up to ``n``) of ``frames``, whose rebuilt times are ``t``; a capture's reads
    also have their delivery times, ``publish``."""

    data: np.ndarray
    offset: int
    starts: np.ndarray
    ends: np.ndarray
    times: np.ndarray
    f0: np.ndarray
    frames: Columns
    t: np.ndarray
    n: int
    publish: np.ndarray | None = None  # when each read was delivered (s, NaN: not known); None: none is

    @classmethod
    def empty(cls, data: np.ndarray, offset: int, frames: Columns) -> Placed:
        none = np.empty(0, np.int64)
        return cls(data, offset, none, none, np.empty(0), none, frames, np.empty(0), 0)

    def frame(self, j: int) -> Frame:
        """Frame j stamped with its time."""
        return _stamp(self.frames.frame(j), float(self.t[j]))

    def messages(self) -> list[tuple[float, bytes, list[Frame]]]:
        """As (t, bytes, frames stamped with their times)."""
        out: list[tuple[float, bytes, list[Frame]]] = []
        if not len(self.f0):
            return out
        f1 = [*self.f0[1:].tolist(), self.n]
        for a, b, t, i, j in zip(self.starts.tolist(), self.ends.tolist(), self.times.tolist(),
                                 self.f0.tolist(), f1, strict=True):
            frames = [self.frame(x) for x in range(i, j)]
            out.append((t, self.data[a - self.offset:b - self.offset].tobytes(), frames))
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


def pieces(path: Path, progress: Any = None, size: int = PIECE) -> Iterator[bytes]:
    """The bytes of a file in pieces of ``size``, read in ``chunks`` (the progress bar advancing by each)."""
    piece = bytearray()
    for chunk in chunks(path, progress):
        piece += chunk
        if len(piece) >= size:
            yield bytes(piece)
            piece.clear()
    if piece:
        yield bytes(piece)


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
