"""Whole-input decoding of a Superstar II port (``drivers.batch``): the kernel frames the binary messages
in one pass (SOH, ID and its complement, the ID's length, the 16-bit sum) and records every #20, the
1 Hz fix, for ``codec``'s own #20 decode; NMEA sentences, requests and the other messages go through the
streaming ``_read``."""

from __future__ import annotations

import numba
import numpy as np

from drivers.batch import END, MORE, N_COMMON, SLOW, ST_CHECKSUM, ST_DISCARDED, ST_RESYNCS, BatchMixin
from drivers.frames import Frame
from drivers.superstar2 import codec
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

COUNTERS = ("bad_length",)
_BAD_LENGTH = N_COMMON


def _length_table() -> np.ndarray:
    """Per message ID the data length it must have: >= 0 fixed, -1 any, -2 #23's 11 + 11 n."""
    table = np.full(256, -1, np.int64)
    for msg_id, n in DATA_LENGTH.items():
        table[msg_id] = n
    table[MEASUREMENTS] = -2
    return table


_LENGTH = _length_table()


@numba.njit(cache=True)
def _scan(d, i, in_sync, k, pos, code, st, length, soh, nav, request_bit, max_request, m_head,
          m_size):  # pragma: no cover - compiled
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
            return i, in_sync, SLOW, k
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


class Decoder(BatchMixin, codec.Decoder):
    """The Superstar II decoder, fastest fed whole; the same frames and statistics as ``codec.Decoder``."""

    COUNTERS = COUNTERS
    MIN_PACKET = 6

    def _kernel(self, arr: np.ndarray, i: int, in_sync: bool, k: int) -> tuple[int, bool, int, int]:
        i, in_sync, stop, k = _scan(arr, i, in_sync, k, self._pos, self._code, self._st, _LENGTH, SOH,
                                    NAV_LLA, REQUEST_BIT, MAX_REQUEST_DATA, MEASUREMENT_HEADER,
                                    MEASUREMENT_SIZE)
        return int(i), bool(in_sync), int(stop), int(k)

    def _build(self, arr: np.ndarray, pos: np.ndarray, code: np.ndarray) -> list[Frame]:
        decode = codec._decode_nav
        buf = self._buf  # the bytes arr views
        return [decode(buf, p, t) for p, t in zip(pos.tolist(), self._times(pos), strict=True)]
