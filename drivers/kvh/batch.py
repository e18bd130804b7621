"""Whole-input decoding of a C100 line (``drivers.batch``): the kernel frames every NMEA sentence in one
pass (start, ``*hh`` checksum, line end) and reads the compass's own ``$HCHDM,ddd.d,M`` itself, digits
to tenths of a degree, with no Python object per sentence; other sentences are counted as unknown, and
whatever is spelled otherwise (HDT, HDG, another talker, other digits, ``%``, ``=`` commands) goes
through the streaming ``_read``. ``replies`` and ``require_checksum=False`` are left to the streaming
decoder."""

from __future__ import annotations

import math
from itertools import repeat

import numba
import numpy as np

from drivers import nmea_kernels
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
    build_frames,
)
from drivers.frames import Frame, HeadingFrame
from drivers.kvh import codec
from drivers.kvh.sentences import SENTENCES
from drivers.nmea_kernels import hex_digit, is_alpha
from drivers.numba_cache import refresh

COUNTERS = ("bad_fields",)
_BAD_FIELDS = N_COMMON
_MAX = 100  # drivers.nmea.MAX_LENGTH
# the sentence formatters (three letters) the compass decoder knows, as 24-bit numbers
_KNOWN = np.array([int.from_bytes(k.encode(), "big") for k in SENTENCES], np.int64)
_HDM = int.from_bytes(b"HDM", "big")


@numba.njit(cache=True)
def _scan(d, i, in_sync, k, pos, code, st, known, hdm):  # pragma: no cover - compiled
    n_end = d.shape[0]
    while i < n_end:
        c = d[i]
        if in_sync and (c == 0x0D or c == 0x0A):
            i += 1
            continue
        j = i
        while j < n_end and not (d[j] == 0x24 or d[j] == 0x25 or d[j] == 0x3D):
            j += 1
        if j > i:
            if in_sync:
                st[ST_RESYNCS] += 1
                in_sync = False
            st[ST_DISCARDED] += j - i
            i = j
            if i >= n_end:
                return i, in_sync, END, k
        if d[i] != 0x24:
            return i, in_sync, SLOW, k
        # drivers.nmea.read with the checksum required
        stop = min(i + _MAX, n_end)
        star = i + 1
        while star < stop and d[star] != 0x2A:
            star += 1
        bad = False
        if star >= stop:  # no '*' yet: a bare line end or too long is no sentence; else wait
            if n_end - i < _MAX:
                eol = i + 1
                while eol < n_end and d[eol] != 0x0D and d[eol] != 0x0A:
                    eol += 1
                if eol >= n_end:
                    return i, in_sync, MORE, k
            bad = True
        else:
            if n_end < star + 3:
                return i, in_sync, MORE, k
            x = 0
            dollar = False
            for p in range(i + 1, star):
                b = d[p]
                if b < 0x20 or b > 0x7E:
                    bad = True
                    break
                if b == 0x24:
                    dollar = True
                x ^= b
            if not bad:
                h1 = hex_digit(d[star + 1])
                h2 = hex_digit(d[star + 2])
                if h1 < 0 or h2 < 0:
                    bad = True
                elif h1 * 16 + h2 != x:
                    st[ST_CHECKSUM] += 1
                    bad = True
                elif dollar:  # '$' only starts a sentence: this one was cut short by the next
                    bad = True
        if bad:
            if in_sync:
                st[ST_RESYNCS] += 1
                in_sync = False
            st[ST_DISCARDED] += 1
            i += 1
            continue
        end = star + 3
        if end < n_end and d[end] == 0x0D:
            end += 1
        if end < n_end and d[end] == 0x0A:
            end += 1
        comma = i + 1
        while comma < star and d[comma] != 0x2C:
            comma += 1
        is_addr = comma - i - 1 == 5
        if is_addr:
            for p in range(i + 1, comma):
                if not is_alpha(d[p]):
                    is_addr = False
        fmt = (int(d[i + 3]) << 16 | int(d[i + 4]) << 8 | int(d[i + 5])) if is_addr else -1
        is_known = False
        for kf in known:
            if kf == fmt:
                is_known = True
        if not is_known:
            st[ST_UNKNOWN] += 1
            in_sync = True
            i = end
            continue
        # the compass's own spelling: $HCHDM,ddd.d,M*hh
        if (fmt == hdm and star - i == 14 and d[i + 1] == 0x48 and d[i + 2] == 0x43 and d[i + 10] == 0x2E
                and d[i + 12] == 0x2C and d[i + 13] == 0x4D):
            tenths = 0
            digits = True
            for p in (i + 7, i + 8, i + 9, i + 11):
                if d[p] < 0x30 or d[p] > 0x39:
                    digits = False
                tenths = tenths * 10 + (int(d[p]) - 0x30)
            if digits:
                in_sync = True
                if tenths > 3600:
                    st[_BAD_FIELDS] += 1
                else:
                    pos[k] = i
                    code[k] = tenths
                    k += 1
                i = end
                continue
        return i, in_sync, SLOW, k
    return i, in_sync, END, k


@numba.njit(cache=True)
def _scan_reads(d, ends, r, i, in_sync, k, done, stops, pos, code, st, known, hdm):  # pragma: no cover
    """``_scan`` read by read (``BatchMixin.feed_reads``): up to each read's end in turn."""
    while r < ends.shape[0]:
        i, in_sync, stop, k = _scan(d[:ends[r]], i, in_sync, k, pos, code, st, known, hdm)
        if stop == SLOW:
            return r, i, in_sync, stop, k
        done[r] = k
        stops[r] = i
        r += 1
    return r, i, in_sync, END, k


class Decoder(BatchMixin, codec.Decoder):
    """The C100 decoder, fastest fed whole; the same frames and statistics as ``codec.Decoder``."""

    COUNTERS = COUNTERS
    MIN_PACKET = 17  # $HCHDM,ddd.d,M*hh

    def __init__(self, baud: int | None = None, require_checksum: bool = True, replies: bool = False) -> None:
        super().__init__(baud, require_checksum, replies)
        self._batch_ok = require_checksum and not replies

    def _kernel(self, arr: np.ndarray, i: int, in_sync: bool, k: int) -> tuple[int, bool, int, int]:
        i, in_sync, stop, k = _scan(arr, i, in_sync, k, self._pos, self._code, self._st, _KNOWN, _HDM)
        return int(i), bool(in_sync), int(stop), int(k)

    def _kernel_reads(self, arr: np.ndarray, ends: np.ndarray, r: int, i: int, in_sync: bool, k: int,
                      done: np.ndarray, stops: np.ndarray) -> tuple[int, int, bool, int, int]:
        r, i, in_sync, stop, k = _scan_reads(arr, ends, r, i, in_sync, k, done, stops, self._pos, self._code,
                                             self._st, _KNOWN, _HDM)
        return int(r), int(i), bool(in_sync), int(stop), int(k)

    def _build(self, arr: np.ndarray, pos: np.ndarray, code: np.ndarray) -> list[Frame]:
        # float of "ddd.d" is tenths / 10 exactly: both are the double nearest the decimal number
        heading = list(map(math.radians, (code / 10.0).tolist()))
        return build_frames(HeadingFrame, len(pos), {"device": repeat(codec.DEVICE), "kind": repeat("HDM"),
                                                     "t": self._times(pos), "heading": heading})

    def _build_columns(self, arr: np.ndarray, pos: np.ndarray, code: np.ndarray) -> Columns:
        heading = np.radians(code / 10.0)
        n = len(pos)
        return Columns(self._time_array(pos), np.zeros(n, np.int16), np.arange(n, dtype=np.int64),
                       [Group(HeadingFrame, codec.DEVICE, "HDM", n, {"heading": heading})], [])


refresh(globals(), nmea_kernels)
