"""Byte tests the NMEA batch kernels share (``drivers.kvh.batch``, ``drivers.superstar2.batch``): compiled,
called from inside their scans. A kernel module that uses them ends with
``drivers.numba_cache.refresh(globals(), nmea_kernels)``, so a change here recompiles its scan."""

from __future__ import annotations

import numba


@numba.njit(cache=True)
def hex_digit(c):  # pragma: no cover - compiled
    """The value of an ASCII hex digit (either case), -1 for any other byte."""
    if 0x30 <= c <= 0x39:
        return c - 0x30
    if 0x41 <= c <= 0x46:
        return c - 0x41 + 10
    if 0x61 <= c <= 0x66:
        return c - 0x61 + 10
    return -1


@numba.njit(cache=True)
def is_alpha(c):  # pragma: no cover - compiled
    """An ASCII letter (a sentence's talker and formatter are letters)."""
    return (0x41 <= c <= 0x5A) or (0x61 <= c <= 0x7A)
