"""Whole-input decoding of a Superstar II port (``drivers.batch``): the kernel frames the binary messages
and NMEA sentences in one pass (SOH, ID and its complement, the ID's length, the 16-bit sum; ``$``, the
``*hh`` checksum, the line end) and records every #20, the 1 Hz fix, for ``codec``'s own #20 decode.
GGA and RMC it reads itself, field by field, into numbers (no Python object per sentence): every number
in the plain spelling the receiver prints (digits, one point, a sign where one may be; at most 15
digits) is the double ``float`` gives, as an integer over an exact power of ten, and the range checks of
``nmea_sentences`` (angles, time of day, date) are the same. A sentence spelled any other way, VTG, GSA,
requests and the other binary messages go through the streaming ``_read``.

What the kernel recorded comes out per kind as a ``Group`` of columns (``feed_columns``, what convert
takes: #20's payload fields as arrays, GGA's and RMC's numbers with NaN where a field was empty), and
``feed``'s frames are built from the same columns, so the two cannot differ."""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import repeat
from typing import Any

import numba
import numpy as np

from drivers import nmea, nmea_kernels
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
    gather,
    table_dtype,
)
from drivers.frames import Frame, GpsFrame
from drivers.nmea_kernels import hex_digit, is_alpha
from drivers.numba_cache import refresh
from drivers.superstar2 import codec, nmea_sentences
from drivers.superstar2.messages import (
    DATA_LENGTH,
    MAX_REQUEST_DATA,
    MEASUREMENT_HEADER,
    MEASUREMENT_SIZE,
    MEASUREMENTS,
    NAV_LLA,
    REQUEST_BIT,
    SOH,
)

COUNTERS = ("bad_length", "bad_sentence")
_BAD_LENGTH, _BAD_SENTENCE = N_COMMON, N_COMMON + 1
_MAX = nmea.MAX_LENGTH
_GGA, _RMC = 1, 2  # item codes beside #20 (its message ID)
_NV = 12  # numbers kept per sentence, the talker last
_POW10 = np.array([10.0**k for k in range(16)])  # exact doubles
_DEG = nmea_sentences._DEG
_KNOT = nmea_sentences.KNOT
_FORMATTERS = np.array([int.from_bytes(k.encode(), "big") for k in ("GGA", "RMC", "VTG", "GSA")], np.int64)


def _length_table() -> np.ndarray:
    """Per message ID the data length it must have: >= 0 fixed, -1 any, -2 #23's 11 + 11 n."""
    table = np.full(256, -1, np.int64)
    for msg_id, n in DATA_LENGTH.items():
        table[msg_id] = n
    table[MEASUREMENTS] = -2
    return table


_LENGTH = _length_table()

# What ``_sentence`` found at a '$' (besides _GGA and _RMC, a sentence read into ``vals``).
_R_MORE, _R_SLOW, _R_BAD, _R_SKIP = -1, -2, -3, -4


@numba.njit(cache=True)
def _number(d, a, b, signed, pow10):  # pragma: no cover - compiled
    """``float(d[a:b])`` for the plain spelling [-]digits[.digits] (at most 15 digits): (1, value);
    an empty field (1, nan) for None; (0, 0.0) for any other spelling."""
    if a == b:
        return 1, np.nan
    p = a
    neg = False
    if signed and d[p] == 0x2D:
        neg = True
        p += 1
    m = 0
    nd = 0
    k = 0
    dot = False
    while p < b:
        c = d[p]
        if 0x30 <= c <= 0x39:
            m = m * 10 + (int(c) - 0x30)
            nd += 1
            if dot:
                k += 1
        elif c == 0x2E and not dot and nd > 0:
            dot = True
        else:
            return 0, 0.0
        p += 1
    if nd == 0 or nd > 15 or (dot and k == 0):
        return 0, 0.0
    v = m / pow10[k]  # one correctly rounded division of exact values: the double nearest the decimal
    return 1, -v if neg else v


@numba.njit(cache=True)
def _integer(d, a, b):  # pragma: no cover - compiled
    """``int(d[a:b])`` for plain digits (at most 15): (1, value); empty (1, nan); else (0, 0.0)."""
    if a == b:
        return 1, np.nan
    if b - a > 15:
        return 0, 0.0
    m = 0
    for p in range(a, b):
        c = d[p]
        if c < 0x30 or c > 0x39:
            return 0, 0.0
        m = m * 10 + (int(c) - 0x30)
    return 1, float(m)


@numba.njit(cache=True)
def _floor_div(x, y):  # pragma: no cover - compiled
    """Python's ``x // y`` for floats (CPython's float_floor_div)."""
    mod = np.fmod(x, y)  # C fmod, exact
    div = (x - mod) / y
    if mod != 0.0 and ((y < 0.0) != (mod < 0.0)):
        div -= 1.0
    if div != 0.0:
        fl = math.floor(div)
        if div - fl > 0.5:
            fl += 1.0
        return fl
    return math.copysign(0.0, x / y)


@numba.njit(cache=True)
def _angle(d, a, b, ha, hb, pos_c, neg_c, pow10, deg_rad):  # pragma: no cover - compiled
    """``nmea_sentences._angle``: (1, rad or nan), (0, _) another spelling, (-1, _) its ValueError."""
    ok, x = _number(d, a, b, False, pow10)
    if ok == 0:
        return 0, 0.0
    if a == b:
        return 1, np.nan
    deg = _floor_div(x, 100.0)
    hemi_ok = hb - ha == 1 and (d[ha] == pos_c or d[ha] == neg_c)
    minutes = x - deg * 100.0
    if not hemi_ok or not (0.0 <= minutes < 60.0) or deg > 180.0:
        return -1, 0.0
    rad = (deg + (x - deg * 100.0) / 60.0) * deg_rad
    return 1, -rad if d[ha] == neg_c else rad


@numba.njit(cache=True)
def _time_of_day(d, a, b, pow10):  # pragma: no cover - compiled
    """``nmea_sentences._time_of_day``: (1, s or nan), (0, _) another spelling, (-1, _) its ValueError."""
    if a == b:
        return 1, np.nan
    if b - a < 5:
        return 0, 0.0
    for p in range(a, a + 4):
        if d[p] < 0x30 or d[p] > 0x39:
            return 0, 0.0
    ok, sec = _number(d, a + 4, b, False, pow10)
    if ok == 0:
        return 0, 0.0
    h = (int(d[a]) - 0x30) * 10 + int(d[a + 1]) - 0x30
    m = (int(d[a + 2]) - 0x30) * 10 + int(d[a + 3]) - 0x30
    if b - a < 6 or h > 23 or m > 59 or not (0.0 <= sec < 61.0):
        return -1, 0.0
    return 1, float(h * 3600 + m * 60) + sec


@numba.njit(cache=True)
def _midnight(d, a, b):  # pragma: no cover - compiled
    """``nmea_sentences._date``: (1, POSIX s of the ddmmyy's midnight), (-1, _) its ValueError."""
    if b - a != 6:
        return -1, 0.0
    for p in range(a, b):
        if d[p] < 0x30 or d[p] > 0x39:
            return -1, 0.0
    day = (int(d[a]) - 0x30) * 10 + int(d[a + 1]) - 0x30
    month = (int(d[a + 2]) - 0x30) * 10 + int(d[a + 3]) - 0x30
    yy = (int(d[a + 4]) - 0x30) * 10 + int(d[a + 5]) - 0x30
    year = yy + (1900 if yy >= 80 else 2000)
    if month < 1 or month > 12:
        return -1, 0.0
    leap = (year % 4 == 0 and year % 100 != 0) or year % 400 == 0
    days_in = (31, 29 if leap else 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31)
    if day < 1 or day > days_in[month - 1]:
        return -1, 0.0
    # days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's days_from_civil)
    y = year - 1 if month <= 2 else year
    era = y // 400
    yoe = y - era * 400
    mp = month - 3 if month > 2 else month + 9
    doy = (153 * mp + 2) // 5 + day - 1
    doe = yoe * 365 + yoe // 4 - yoe // 100 + doy
    return 1, float((era * 146097 + doe - 719468) * 86400)


@numba.njit(cache=True)
def _sentence(d, i, k, vals, st, formatters, pow10, deg_rad, knot):  # pragma: no cover - compiled
    """The sentence at ``d[i] == '$'`` as ``drivers.nmea.read`` and ``nmea_sentences.decode`` take it:
    (_GGA | _RMC, end) read into ``vals[k]``; (_R_SKIP, end) consumed without a frame (an unknown
    sentence, counted); _R_BAD (counted where the streaming decoder counts); _R_MORE; _R_SLOW."""
    n_end = d.shape[0]
    stop = min(i + _MAX, n_end)
    star = i + 1
    while star < stop and d[star] != 0x2A:
        star += 1
    if star >= stop:  # no '*' yet: a bare line end or too long is no sentence; else wait
        if n_end - i < _MAX:
            eol = i + 1
            while eol < n_end and d[eol] != 0x0D and d[eol] != 0x0A:
                eol += 1
            if eol >= n_end:
                return _R_MORE, 0
        return _R_BAD, 0
    if n_end < star + 3:
        return _R_MORE, 0
    x = 0
    for p in range(i + 1, star):
        b = d[p]
        if b < 0x20 or b > 0x7E:
            return _R_BAD, 0
        x ^= b
    h1 = hex_digit(d[star + 1])
    h2 = hex_digit(d[star + 2])
    if h1 < 0 or h2 < 0:
        return _R_BAD, 0
    if h1 * 16 + h2 != x:
        st[ST_CHECKSUM] += 1
        return _R_BAD, 0
    end = star + 3
    if end < n_end and d[end] == 0x0D:
        end += 1
    if end < n_end and d[end] == 0x0A:
        end += 1
    # fields: starts[f] .. stops[f], the address first
    starts = np.empty(40, np.int64)
    stops = np.empty(40, np.int64)
    nf = 0
    a = i + 1
    for p in range(i + 1, star + 1):
        if p == star or d[p] == 0x2C:
            if nf == 40:
                return _R_SLOW, 0
            starts[nf] = a
            stops[nf] = p
            nf += 1
            a = p + 1
    a0 = starts[0]
    if stops[0] - a0 != 5 or not (is_alpha(d[a0]) and is_alpha(d[a0 + 1])):
        st[ST_UNKNOWN] += 1
        return _R_SKIP, end
    fmt = int(d[a0 + 2]) << 16 | int(d[a0 + 3]) << 8 | int(d[a0 + 4])
    which = -1
    for q in range(formatters.shape[0]):
        if formatters[q] == fmt:
            which = q
    if which < 0:
        st[ST_UNKNOWN] += 1
        return _R_SKIP, end
    if which > 1:  # VTG, GSA
        return _R_SLOW, 0
    row = vals[k]
    row[:] = np.nan
    row[_NV - 1] = int(d[a0]) << 8 | int(d[a0 + 1])  # the talker
    if which == 0:  # GGA: time, lat, N/S, lon, E/W, quality, sats, HDOP, alt, M, geoid, M, age, station
        if nf < 15:
            return _bad(st)
        ok_t, tod = _time_of_day(d, starts[1], stops[1], pow10)
        ok_a, lat = _angle(d, starts[2], stops[2], starts[3], stops[3], 0x4E, 0x53, pow10, deg_rad)
        ok_o, lon = _angle(d, starts[4], stops[4], starts[5], stops[5], 0x45, 0x57, pow10, deg_rad)
        ok_q, quality = _integer(d, starts[6], stops[6])
        ok_s, sats = _integer(d, starts[7], stops[7])
        ok_h, hdop = _number(d, starts[8], stops[8], False, pow10)
        ok_z, height = _number(d, starts[9], stops[9], True, pow10)
        ok_g, geoid = _number(d, starts[11], stops[11], True, pow10)
        ok_d, age = _number(d, starts[13], stops[13], False, pow10)
        if min(ok_t, ok_a, ok_o, ok_q, ok_s, ok_h, ok_z, ok_g, ok_d) == 0:
            return _R_SLOW, 0
        if min(ok_t, ok_a, ok_o) < 0:
            return _bad(st)
        row[0], row[1], row[2], row[3], row[4] = tod, lat, lon, quality, sats
        row[5], row[6], row[7], row[8] = hdop, height, geoid, age
        row[9] = starts[14]  # the station's text, taken as it is
        row[10] = stops[14]
        return _GGA, end
    # RMC: time, status, lat, N/S, lon, E/W, knots, track, date, magvar, E/W[, FAA mode]
    if nf < 12:
        return _bad(st)
    if stops[2] - starts[2] > 1 or (nf > 12 and stops[12] - starts[12] > 1):
        return _R_SLOW, 0
    ok_t, tod = _time_of_day(d, starts[1], stops[1], pow10)
    ok_a, lat = _angle(d, starts[3], stops[3], starts[4], stops[4], 0x4E, 0x53, pow10, deg_rad)
    ok_o, lon = _angle(d, starts[5], stops[5], starts[6], stops[6], 0x45, 0x57, pow10, deg_rad)
    ok_k, knots = _number(d, starts[7], stops[7], False, pow10)
    ok_r, track = _number(d, starts[8], stops[8], False, pow10)
    ok_v, var = _number(d, starts[10], stops[10], False, pow10)
    if min(ok_t, ok_a, ok_o, ok_k, ok_r, ok_v) == 0:
        return _R_SLOW, 0
    if min(ok_t, ok_a, ok_o) < 0:
        return _bad(st)
    utc = np.nan
    if stops[9] > starts[9] and not np.isnan(tod):
        ok_u, midnight = _midnight(d, starts[9], stops[9])
        if ok_u < 0:
            return _bad(st)
        utc = midnight + tod
        tod = np.nan
    if not np.isnan(var) and stops[11] - starts[11] == 1 and d[starts[11]] == 0x57:
        var = -var
    row[0], row[1], row[2] = tod, lat, lon
    row[3] = knots * knot
    row[4] = track * deg_rad
    row[5] = utc
    row[6] = var * deg_rad
    row[7] = d[starts[2]] if stops[2] > starts[2] else -1  # status: its letter, -1 empty
    row[8] = -2 if nf <= 12 else (d[starts[12]] if stops[12] > starts[12] else -1)  # FAA mode, -2 none
    return _RMC, end


@numba.njit(cache=True)
def _bad(st):  # pragma: no cover - compiled
    """A sentence whose fields do not parse (the streaming decoder's ValueError): counted, dropped."""
    st[_BAD_SENTENCE] += 1
    return _R_BAD, 0


@numba.njit(cache=True)
def _scan(d, i, in_sync, k, pos, code, st, length, soh, nav, request_bit, max_request, m_head,
          m_size, vals, formatters, pow10, deg_rad, knot):  # pragma: no cover - compiled
    n_end = d.shape[0]
    while i < n_end:
        c = d[i]
        if in_sync and (c == 0x0D or c == 0x0A):
            i += 1
            continue
        j = i
        while j < n_end and d[j] != soh and d[j] != 0x24:
            j += 1
        if j > i:
            if in_sync:
                st[ST_RESYNCS] += 1
                in_sync = False
            st[ST_DISCARDED] += j - i
            i = j
            if i >= n_end:
                return i, in_sync, END, k
        if d[i] == 0x24:
            r, end = _sentence(d, i, k, vals, st, formatters, pow10, deg_rad, knot)
            if r == _R_MORE:
                return i, in_sync, MORE, k
            if r == _R_SLOW:
                return i, in_sync, SLOW, k
            if r == _R_BAD:
                if in_sync:
                    st[ST_RESYNCS] += 1
                    in_sync = False
                st[ST_DISCARDED] += 1
                i += 1
                continue
            in_sync = True
            if r == _GGA or r == _RMC:
                pos[k] = i
                code[k] = r
                k += 1
            i = end
            continue
        avail = n_end - i
        bad = False
        if avail < 4:
            if avail == 3 and d[i + 1] ^ d[i + 2] != 0xFF:
                bad = True
            else:
                return i, in_sync, MORE, k
        else:
            msg_id = np.int64(d[i + 1])
            n = np.int64(d[i + 3])
            if d[i + 2] ^ msg_id != 0xFF:
                bad = True
            else:
                if msg_id & request_bit:
                    ok = n <= max_request
                else:
                    want = length[msg_id]
                    if want >= 0:
                        ok = n == want
                    elif want == -2:
                        ok = n >= m_head and (n - m_head) % m_size == 0
                    else:
                        ok = True
                if not ok:
                    st[_BAD_LENGTH] += 1
                    bad = True
                else:
                    end = i + n + 6
                    if n_end < end:
                        return i, in_sync, MORE, k
                    total = np.int64(0)
                    for p in range(i, end - 2):
                        total += d[p]
                    if total & 0xFFFF != (np.int64(d[end - 2]) | np.int64(d[end - 1]) << 8):
                        st[ST_CHECKSUM] += 1
                        bad = True
                    elif msg_id == nav:
                        pos[k] = i
                        code[k] = msg_id
                        k += 1
                        in_sync = True
                        i = end
                        continue
                    else:
                        return i, in_sync, SLOW, k
        if bad:
            if in_sync:
                st[ST_RESYNCS] += 1
                in_sync = False
            st[ST_DISCARDED] += 1
            i += 1
    return i, in_sync, END, k


@numba.njit(cache=True)
def _scan_reads(d, ends, r, i, in_sync, k, done, stops, pos, code, st, length, soh, nav, request_bit,
                max_request, m_head, m_size, vals, formatters, pow10, deg_rad, knot):  # pragma: no cover
    """``_scan`` read by read (``BatchMixin.feed_reads``): up to each read's end in turn."""
    while r < ends.shape[0]:
        i, in_sync, stop, k = _scan(d[:ends[r]], i, in_sync, k, pos, code, st, length, soh, nav, request_bit,
                                    max_request, m_head, m_size, vals, formatters, pow10, deg_rad, knot)
        if stop == SLOW:
            return r, i, in_sync, stop, k
        done[r] = k
        stops[r] = i
        r += 1
    return r, i, in_sync, END, k


class Decoder(BatchMixin, codec.Decoder):
    """The Superstar II decoder, fastest fed whole; the same frames and statistics as ``codec.Decoder``."""

    COUNTERS = COUNTERS
    MIN_PACKET = 6

    def _kernel(self, arr: np.ndarray, i: int, in_sync: bool, k: int) -> tuple[int, bool, int, int]:
        i, in_sync, stop, k = _scan(arr, i, in_sync, k, self._pos, self._code, self._st, _LENGTH, SOH,
                                    NAV_LLA, REQUEST_BIT, MAX_REQUEST_DATA, MEASUREMENT_HEADER,
                                    MEASUREMENT_SIZE, self._vals, _FORMATTERS, _POW10, _DEG, _KNOT)
        return int(i), bool(in_sync), int(stop), int(k)

    def _kernel_reads(self, arr: np.ndarray, ends: np.ndarray, r: int, i: int, in_sync: bool, k: int,
                      done: np.ndarray, stops: np.ndarray) -> tuple[int, int, bool, int, int]:
        r, i, in_sync, stop, k = _scan_reads(arr, ends, r, i, in_sync, k, done, stops, self._pos, self._code,
                                             self._st, _LENGTH, SOH, NAV_LLA, REQUEST_BIT, MAX_REQUEST_DATA,
                                             MEASUREMENT_HEADER, MEASUREMENT_SIZE, self._vals, _FORMATTERS,
                                             _POW10, _DEG, _KNOT)
        return int(r), int(i), bool(in_sync), int(stop), int(k)

    def _alloc(self, cap: int) -> None:
        self._vals = np.empty((cap, _NV), np.float64)

    def _build(self, arr: np.ndarray, pos: np.ndarray, code: np.ndarray) -> list[Frame]:
        times = np.empty(len(pos), object)
        times[:] = self._times(pos)
        out = np.empty(len(pos), object)
        for sel, grp in self._groups(arr, pos, code):
            out[sel] = grp.frames(np.arange(len(sel)), times[sel].tolist())
        frames: list[Frame] = out.tolist()
        return frames

    def _build_columns(self, arr: np.ndarray, pos: np.ndarray, code: np.ndarray) -> Columns:
        n = len(pos)
        group = np.empty(n, np.int16)
        row = np.empty(n, np.int64)
        groups: list[Group] = []
        for sel, grp in self._groups(arr, pos, code):
            group[sel] = len(groups)
            row[sel] = np.arange(len(sel))
            groups.append(grp)
        return Columns(self._time_array(pos), group, row, groups, [])

    def _groups(self, arr: np.ndarray, pos: np.ndarray, code: np.ndarray) -> list[tuple[np.ndarray, Group]]:
        """(the items of each kind, their columns): #20 from its payload, GGA and RMC from the numbers
        the kernel read."""
        out = []
        for which in (NAV_LLA, _GGA, _RMC):
            sel = np.flatnonzero(code == which)
            if not len(sel):
                continue
            if which == NAV_LLA:
                grp = _nav_group(gather(arr, pos[sel] + 4, _NAV_DTYPE.itemsize).view(_NAV_DTYPE).reshape(-1))
            elif which == _GGA:
                grp = _gga_group(self._buf, self._vals[sel])
            else:
                grp = _rmc_group(self._vals[sel])
            out.append((sel, grp))
        return out


# -- the frames of each kind as columns ------------------------------------------------------------------
_nav_dtype = table_dtype(codec._NAV.format)
assert _nav_dtype is not None
_NAV_DTYPE: np.dtype = _nav_dtype
(_HOURS, _MINUTE, _SEC, _DAY, _MONTH, _YEAR, _LAT, _LON, _ALT, _SPEED, _TRACK, _VN, _VE, _VU, _HFOM, _VFOM,
 _HDOP, _VDOP, _NAVMODE, _SVS, _OPMODE, _RESERVED) = _NAV_DTYPE.names or ()  # the fields in wire order
_MODE_NAMES = np.array(codec._MODES, object)


def _nav_group(rec: np.ndarray) -> Group:
    """#20s (the payload records) as ``codec._decode_nav`` reads each."""
    hours = rec[_HOURS].astype(np.int64)
    hour, minute, sec = hours & 0x1F, rec[_MINUTE].astype(np.int64), rec[_SEC].astype(np.float64)
    year, month, day = rec[_YEAR].astype(np.int64), rec[_MONTH].astype(np.int64), rec[_DAY].astype(np.int64)
    dates = year * 10000 + month * 100 + day
    uniq, inv = np.unique(dates, return_inverse=True)
    mids = [codec._midnight(d // 10000, d // 100 % 100, d % 100) for d in uniq.tolist()]
    midnight = np.array([np.nan if m is None else m for m in mids], np.float64)[inv.reshape(-1)]
    valid = ~np.isnan(midnight) & (hour <= 23) & (minute <= 59) & (sec >= 0.0) & (sec < 61.0)
    utc = np.where(valid, midnight + (hour * 3600 + minute * 60).astype(np.float64) + sec, np.nan)
    nav, svs = rec[_NAVMODE].astype(np.int64), rec[_SVS].astype(np.int64)
    columns = {
        "lat": rec[_LAT], "lon": rec[_LON], "height": rec[_ALT],
        "vel_enu": np.stack([rec[_VE], rec[_VN], rec[_VU]], axis=1), "speed": rec[_SPEED],
        "track": rec[_TRACK], "hfom": rec[_HFOM], "vfom": rec[_VFOM],
        "hdop": rec[_HDOP].astype(np.float64) * 0.1, "vdop": rec[_VDOP].astype(np.float64) * 0.1,
        "sats": svs & 0x0F, "mode": _MODE_NAMES[nav & 0x1F], "utc": utc,
        # what goes to ``extra``
        "hours": hours, "minute": minute, "sec": sec, "day": day, "month": month, "year": year,
        "nav_mode": nav, "svs": svs, "op_mode": rec[_OPMODE], "reserved": rec[_RESERVED]}
    return Group(GpsFrame, codec.DEVICE, codec._KIND20, len(rec), columns, frozenset({"utc"}), _nav_frames)


def _nav_frames(g: Group, rows: np.ndarray, times: Sequence[float | None]) -> list[GpsFrame]:
    c = {k: col[rows] for k, col in g.columns.items()}
    nav, svs = c["nav_mode"], c["svs"]
    extras = [{"utc_uncorrected": bool(h & 0x20), "hours_reserved": h >> 6, "utc_seconds": s, "nav_mode": m,
               "confidence": k, "sv_flags": f, "op_mode": o, "reserved": r}
              for h, s, m, k, f, o, r in zip(c["hours"].tolist(), c["sec"].tolist(), (nav & 0x1F).tolist(),
                                             (nav >> 5).tolist(), (svs >> 4).tolist(), c["op_mode"].tolist(),
                                             c["reserved"].tolist(), strict=True)]
    utc = c["utc"]
    bad = np.flatnonzero(np.isnan(utc))
    for j, y, mo, d, h, mi in zip(bad.tolist(), c["year"][bad].tolist(), c["month"][bad].tolist(),
                                  c["day"][bad].tolist(), (c["hours"][bad] & 0x1F).tolist(),
                                  c["minute"][bad].tolist(), strict=True):
        extras[j]["utc_invalid"] = (y, mo, d, h, mi)
    ve = c["vel_enu"]
    return build_frames(GpsFrame, len(rows), {
        "device": repeat(codec.DEVICE), "kind": repeat(codec._KIND20), "t": times, "lat": c["lat"].tolist(),
        "lon": c["lon"].tolist(), "height": c["height"].tolist(),
        "vel_enu": list(zip(ve[:, 0].tolist(), ve[:, 1].tolist(), ve[:, 2].tolist(), strict=True)),
        "speed": c["speed"].tolist(), "track": c["track"].tolist(), "hfom": c["hfom"].tolist(),
        "vfom": c["vfom"].tolist(), "hdop": c["hdop"].tolist(), "vdop": c["vdop"].tolist(),
        "sats": c["sats"].tolist(), "mode": c["mode"].tolist(), "utc": _column(utc), "extra": extras})


_TALKERS: dict[int, str] = {}
_gga_mode, _rmc_mode = nmea_sentences._gga_mode, nmea_sentences._rmc_mode


def _talker(code: float) -> str:
    c = int(code)
    name = _TALKERS.get(c)
    if name is None:
        name = _TALKERS[c] = bytes((c >> 8, c & 0xFF)).decode("ascii")
    return name


def _column(col: np.ndarray) -> list[float | None]:
    """A column of numbers with NaN for an empty field: floats, None where empty."""
    return _unset(col, col)


def _ints(col: np.ndarray) -> list[int | None]:
    """A column of whole numbers with NaN for an empty field: ints, None where empty."""
    return _unset(col, np.where(np.isnan(col), 0.0, col).astype(np.int64))


def _unset(col: np.ndarray, values: np.ndarray) -> list[Any]:
    """``values`` as Python numbers, None where ``col`` is NaN (most columns have none or all)."""
    empty = np.isnan(col)
    if not empty.any():
        out: list[Any] = values.tolist()
        return out
    if empty.all():
        return [None] * len(col)
    out = values.tolist()
    for j in np.flatnonzero(empty).tolist():
        out[j] = None
    return out


def _names(col: np.ndarray, name: Any) -> np.ndarray:
    """``name(code)`` of each code of ``col``, called once per distinct code."""
    uniq, inv = np.unique(col, return_inverse=True)
    names = np.empty(len(uniq), object)
    names[:] = [name(c) for c in uniq.tolist()]
    return names[inv.reshape(-1)]


_GGA_UNSET = frozenset({"tod", "lat", "lon", "quality", "sats", "hdop", "height", "geoid_sep", "dgps_age"})
_RMC_UNSET = frozenset({"tod", "lat", "lon", "speed", "track", "utc", "magvar"})


def _gga_group(buf: bytearray, v: np.ndarray) -> Group:
    """GGAs from the numbers the kernel read (``_NV`` a row) and the station texts in ``buf``."""
    stations = np.full(len(v), None, object)
    for j in np.flatnonzero(v[:, 10] > v[:, 9]).tolist():
        stations[j] = buf[int(v[j, 9]):int(v[j, 10])].decode("ascii")
    quality = v[:, 3]
    has_alt = ~np.isnan(v[:, 6])
    # the mode of each (quality, altitude given): the few distinct pairs looked up once
    key = np.where(np.isnan(quality), -1.0, quality) * 2 + has_alt
    modes = _names(key, lambda k: _gga_mode(None if k < 0 else int(k // 2), bool(k % 2)))
    columns = {"tod": v[:, 0], "lat": v[:, 1], "lon": v[:, 2], "quality": quality, "sats": v[:, 4],
               "hdop": v[:, 5], "height": v[:, 6], "geoid_sep": v[:, 7], "dgps_age": v[:, 8],
               "talker": _names(v[:, _NV - 1], _talker), "dgps_station": stations, "mode": modes}
    return Group(GpsFrame, codec.DEVICE, "GGA", len(v), columns, _GGA_UNSET, _gga_frames)


def _gga_frames(g: Group, rows: np.ndarray, times: Sequence[float | None]) -> list[GpsFrame]:
    c = {k: col[rows] for k, col in g.columns.items()}
    extras = [{"talker": t, "quality": q, "geoid_sep": s, "dgps_age": a, "dgps_station": st}
              for t, q, s, a, st in zip(c["talker"].tolist(), _ints(c["quality"]), _column(c["geoid_sep"]),
                                        _column(c["dgps_age"]), c["dgps_station"].tolist(), strict=True)]
    return build_frames(GpsFrame, len(rows), {
        "device": repeat(codec.DEVICE), "kind": repeat("GGA"), "t": times, "lat": _column(c["lat"]),
        "lon": _column(c["lon"]), "height": _column(c["height"]), "hdop": _column(c["hdop"]),
        "sats": _ints(c["sats"]), "mode": c["mode"].tolist(), "tod": _column(c["tod"]), "extra": extras})


def _rmc_group(v: np.ndarray) -> Group:
    """RMCs from the numbers the kernel read."""
    status = _names(v[:, 7], lambda c: "" if c < 0 else chr(int(c)))
    faa = _names(v[:, 8], lambda c: None if c == -2 else ("" if c < 0 else chr(int(c))))
    # the mode of each (status, FAA mode): status + 2 and FAA + 2 (-2: none, -1: empty) in one number
    modes = _names((v[:, 7] + 2) * 1000 + v[:, 8] + 2, lambda k: _rmc_mode(
        "" if k < 2000 else chr(int(k // 1000) - 2),
        None if k % 1000 == 0 else ("" if k % 1000 == 1 else chr(int(k % 1000) - 2))))
    columns = {"tod": v[:, 0], "lat": v[:, 1], "lon": v[:, 2], "speed": v[:, 3], "track": v[:, 4],
               "utc": v[:, 5], "magvar": v[:, 6], "status": status, "faa_mode": faa,
               "talker": _names(v[:, _NV - 1], _talker), "mode": modes}
    return Group(GpsFrame, codec.DEVICE, "RMC", len(v), columns, _RMC_UNSET, _rmc_frames)


def _rmc_frames(g: Group, rows: np.ndarray, times: Sequence[float | None]) -> list[GpsFrame]:
    c = {k: col[rows] for k, col in g.columns.items()}
    extras = [{"talker": t, "status": s, "magvar": m, "faa_mode": f}
              for t, s, m, f in zip(c["talker"].tolist(), c["status"].tolist(), _column(c["magvar"]),
                                    c["faa_mode"].tolist(), strict=True)]
    return build_frames(GpsFrame, len(rows), {
        "device": repeat(codec.DEVICE), "kind": repeat("RMC"), "t": times, "lat": _column(c["lat"]),
        "lon": _column(c["lon"]), "speed": _column(c["speed"]), "track": _column(c["track"]),
        "mode": c["mode"].tolist(), "utc": _column(c["utc"]), "tod": _column(c["tod"]), "extra": extras})


refresh(globals(), nmea_kernels)
