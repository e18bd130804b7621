"""The faults a vehicle's wiring and devices produce, as pure functions over replay schedules.

A serial schedule is ``[(t, bytes)]`` (``t``: first byte of a device write, s, in time order), a CAN
schedule ``[(t, can.Message)]``. Every function takes a schedule and the fault's span ``[start, end)`` on
the schedule's clock and returns a new schedule, in time order; nothing outside the span changes (but
``delay`` and ``clock`` keep the line's order, so a write pushed past the span's end pushes the ones
after it). Randomness comes from a ``random.Random`` the caller seeds: the same seed, the same faults.

Serial: ``silence`` (the cable pulled), ``corrupt`` (bit flips at a rate per byte), ``garbage`` (bursts of
random bytes), ``truncate`` (writes cut short), ``delay`` (added latency and jitter), ``clock`` (device
clock drift in ppm, or a step), ``baud`` (the device sends at another line rate: what a receiver at the
old rate makes of it, sampled bit by bit), ``gps_outage`` (the receiver keeps its epochs and reports no
fix, re-encoded by the drivers' encoders). CAN: ``can_drop``, ``bus_off``, ``can_error`` (error frames),
``babble`` (a node flooding the bus at a share of its bit rate).
"""

from __future__ import annotations

import dataclasses
import math
import random
from collections.abc import Sequence
from typing import Any

import can

from drivers import superstar2
from drivers.frames import GpsFrame
from drivers.superstar2.messages import KIND, NAV_LLA

Serial = list[tuple[float, bytes]]
Can = list[tuple[float, can.Message]]
NO_FIX_FOM = 9999.0  # m: what the receiver reports as its figure of merit without a fix
NO_FIX_DOP = 99.9
NAV_KIND = KIND[NAV_LLA]  # the Superstar II's message #20


def _inside(t: float, start: float, end: float) -> bool:
    return start <= t < end


def silence(schedule: Sequence[tuple[float, Any]], start: float, end: float) -> list[tuple[float, Any]]:
    """Nothing in the span reaches the line (serial or CAN: a pulled cable, a bus that is off)."""
    return [(t, x) for t, x in schedule if not _inside(t, start, end)]


def corrupt(schedule: Serial, start: float, end: float, rate: float, rng: random.Random) -> Serial:
    """Each byte in the span has one of its bits flipped with probability ``rate``."""
    out = []
    for t, data in schedule:
        if _inside(t, start, end):
            b = bytearray(data)
            for i in range(len(b)):
                if rng.random() < rate:
                    b[i] ^= 1 << rng.randrange(8)
            data = bytes(b)
        out.append((t, data))
    return out


def garbage(schedule: Serial, start: float, end: float, rng: random.Random, every: float = 0.5,
            length: int = 32) -> Serial:
    """A burst of ``length`` random bytes every ``every`` s from the span's start, between the writes."""
    bursts = []
    t = start
    while t < end:
        bursts.append((t, bytes(rng.randrange(256) for _ in range(length))))
        t += every
    return sorted([*schedule, *bursts], key=lambda e: e[0])


def truncate(schedule: Serial, start: float, end: float, rng: random.Random, rate: float = 1.0) -> Serial:
    """Writes in the span are cut short (a random part of each kept, at least one byte), each with
    probability ``rate``."""
    out = []
    for t, data in schedule:
        if _inside(t, start, end) and len(data) > 1 and rng.random() < rate:
            data = data[:rng.randrange(1, len(data))]
        out.append((t, data))
    return out


def _in_order(items: list[tuple[float, Any]]) -> list[tuple[float, Any]]:
    """A line keeps its order: a write is never before the one sent before it."""
    out = []
    last = -math.inf
    for t, x in items:
        last = max(t, last)
        out.append((last, x))
    return out


def delay(schedule: Serial, start: float, end: float, rng: random.Random, latency: float = 0.0,
          jitter: float = 0.0) -> Serial:
    """Writes in the span go ``latency`` s late, plus up to ``jitter`` s more (uniform)."""
    return _in_order([(t + latency + rng.uniform(0.0, jitter), x) if _inside(t, start, end) else (t, x)
                      for t, x in schedule])


def clock(schedule: Serial, start: float, end: float, ppm: float = 0.0, step: float = 0.0) -> Serial:
    """The device's clock runs ``ppm`` parts per million fast (negative: slow) from the span's start and
    jumps by ``step`` s at it; after the span it runs true again from where it got to."""
    shift_at_end = (end - start) * ppm * 1e-6 + step
    out = []
    for t, x in schedule:
        if _inside(t, start, end):
            t = t + (t - start) * ppm * 1e-6 + step
        elif t >= end:
            t = t + shift_at_end
        out.append((t, x))
    return _in_order(out)


def uart_receive(data: bytes, sent_baud: int, read_baud: int) -> bytes:
    """What a UART at ``read_baud`` (8N1) reads from ``data`` sent back to back at ``sent_baud``: each
    start bit's falling edge found, the eight data bits sampled at the middle of the receiver's bit
    times. A frame whose stop bit samples low is delivered all the same (as Linux does by default)."""
    if sent_baud == read_baud:
        return bytes(data)
    n_bits = 10 * len(data)
    tx, rx = 1.0 / sent_baud, 1.0 / read_baud

    def level(x: float) -> int:
        k = int(x / tx)
        if k < 0 or k >= n_bits:
            return 1
        pos = k % 10
        if pos == 0:
            return 0
        if pos == 9:
            return 1
        return (data[k // 10] >> (pos - 1)) & 1

    out = bytearray()
    k = 0  # the next sender bit boundary to look at for a falling edge
    while k < n_bits:
        if level(k * tx) == 0 and (k == 0 or level((k - 1) * tx) == 1):
            edge = k * tx
            byte = 0
            for bit in range(8):
                byte |= level(edge + (1.5 + bit) * rx) << bit
            out.append(byte)
            stop = edge + 9.5 * rx  # the receiver looks for the next start bit after its stop sample
            k = max(k + 1, math.ceil(stop / tx))
        else:
            k += 1
    return bytes(out)


def baud(schedule: Serial, start: float, end: float, sent_baud: int, read_baud: int) -> Serial:
    """The device sends at ``sent_baud`` in the span while its reader stays at ``read_baud``: each write
    becomes what the reader's UART makes of it (``uart_receive``)."""
    return [(t, uart_receive(d, sent_baud, read_baud)) if _inside(t, start, end) else (t, d)
            for t, d in schedule]


def no_fix(frame: GpsFrame) -> GpsFrame:
    """The receiver's epoch without a fix: NAV mode "init" (code 0, the fix lost), no satellites used,
    operating mode 0, the last position held, velocities 0, figures of merit 9999 m, DOPs 99.9; an NMEA
    sentence with fix quality 0 (status V)."""
    extra = dict(frame.extra)
    for key in ("nav_mode", "quality", "status", "faa_mode", "fix_type"):
        extra.pop(key, None)
    binary = frame.kind == NAV_KIND
    if binary:
        extra["op_mode"] = 0
    vel = None if frame.vel_enu is None else (0.0, 0.0, 0.0)
    return dataclasses.replace(frame, mode="init" if binary else "none", sats=0, vel_enu=vel,
                               speed=None if frame.speed is None else 0.0,
                               hfom=None if frame.hfom is None else NO_FIX_FOM,
                               vfom=None if frame.vfom is None else NO_FIX_FOM,
                               hdop=None if frame.hdop is None else NO_FIX_DOP,
                               vdop=None if frame.vdop is None else NO_FIX_DOP, extra=extra)


def gps_outage(schedule: Serial, start: float, end: float) -> Serial:
    """The Superstar II in a tunnel: its epochs keep coming at their times, each fix re-encoded as the
    receiver reports no fix (``no_fix``). A write whose bytes do not decode into whole frames (a read
    that split a message) is kept as it was."""
    out = []
    for t, data in schedule:
        if _inside(t, start, end):
            data = _without_fix(data)
        out.append((t, data))
    return out


def _without_fix(data: bytes) -> bytes:
    dec = superstar2.Decoder()
    frames = dec.feed(data, 0.0) + dec.finish()
    again = b"".join(superstar2.encode(f) for f in frames)
    if again != data:
        return data  # not whole frames alone: leave it
    return b"".join(superstar2.encode(no_fix(f)) if isinstance(f, GpsFrame) else superstar2.encode(f)
                    for f in frames)


# -- CAN ------------------------------------------------------------------------------------------------
def can_drop(schedule: Can, start: float, end: float, rate: float, rng: random.Random) -> Can:
    """Each frame in the span is lost with probability ``rate``."""
    return [(t, m) for t, m in schedule if not (_inside(t, start, end) and rng.random() < rate)]


def bus_off(schedule: Can, start: float, end: float) -> Can:
    """No frame in the span: the bus is off."""
    return silence(schedule, start, end)


def can_error(schedule: Can, start: float, end: float, rng: random.Random, rate: float = 10.0) -> Can:
    """Error frames at random times in the span, ``rate`` a second on average (Poisson)."""
    extra = []
    t = start
    while True:
        t += rng.expovariate(rate)
        if t >= end:
            break
        extra.append((t, can.Message(timestamp=t, is_error_frame=True, arbitration_id=0x20000000,
                                     is_extended_id=True, dlc=8, data=bytes(8))))
    return sorted([*schedule, *extra], key=lambda e: e[0])


BABBLE_BITS = 47 + 64  # an 8-byte frame with an 11-bit id, without stuff bits


def babble(schedule: Can, start: float, end: float, rng: random.Random, load: float = 0.5,
           bitrate: int = 500_000, can_id: int = 0x000) -> Can:
    """A node flooding the bus with 8-byte frames of id ``can_id`` (0: the highest priority) taking
    ``load`` of the bus's bit rate through the span; random data."""
    if not 0 < load <= 1:
        raise ValueError("babble load must be in (0, 1]")
    every = BABBLE_BITS / (load * bitrate)
    extra = []
    n = int((end - start) / every)
    for k in range(n):
        t = start + k * every
        extra.append((t, can.Message(timestamp=t, arbitration_id=can_id, is_extended_id=False,
                                     data=bytes(rng.randrange(256) for _ in range(8)))))
    return sorted([*schedule, *extra], key=lambda e: e[0])
