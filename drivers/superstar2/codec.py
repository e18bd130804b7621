"""Framing of the Superstar II port: ``SOH | ID | ~ID | N | data(N) | sum16 (low byte first)`` binary
messages and NMEA sentences interleaved on one line (docs/devices.md#superstar-ii-framing-and-checksum).

Sync is SOH followed by an ID / ones'-complement pair, then N must be the ID's length (requests, ID
with bit 7 set, carry 0 or 1 data byte); the checksum is the 16-bit sum of every byte before it. Any
failure drops one byte and rescans, so a packet that starts inside a damaged one is still found. A
``$`` starts an NMEA sentence (``drivers.nmea``). Unknown IDs and sentence types with a good checksum
are counted and skipped.

Message #20 is the receiver's 1 Hz fix and the bulk of the stream, so its decode is written out by
hand against the table's compiled struct; the other messages walk the table.
"""

from __future__ import annotations

import calendar
import dataclasses
import math
import re
import time
import zlib
from functools import lru_cache
from typing import Any

from drivers import nmea
from drivers.binary import TableCodec
from drivers.frames import Frame, GpsFrame, MessageFrame
from drivers.stream import BAD, NEED_MORE, StreamDecoder
from drivers.superstar2 import fastframe, nmea_sentences
from drivers.superstar2.messages import (
    CODE_OF_MODE,
    DATA_LENGTH,
    ID_OF,
    KIND,
    MAX_REQUEST_DATA,
    MEASUREMENT_HEADER,
    MEASUREMENT_SIZE,
    MEASUREMENTS,
    MESSAGES,
    MODE_OF_CODE,
    NAV_LLA,
    REQUEST,
    REQUEST_BIT,
    SOH,
)

DEVICE = "superstar2"
CODEC = TableCodec(DEVICE, MESSAGES, big_endian=False)
_NAV = CODEC.layout(KIND[NAV_LLA])
_KIND20 = KIND[NAV_LLA]
_DOLLAR = 0x24
_START = re.compile(rb"[\x01$]")
# Up to this many bytes the 16-bit sum never reaches 65521, so Adler-32's first half (1 + sum mod
# 65521, computed in C) is the sum itself; longer frames fall back to sum().
_ADLER_SAFE = 65520 // 255
_gps_frame = fastframe.builder(GpsFrame)
_NAV_NEEDS = ("lat", "lon", "height", "vel_enu", "speed", "track", "hfom", "vfom", "hdop", "vdop")
_MODES = tuple(MODE_OF_CODE.get(c, "none") for c in range(32))


def packet(msg_id: int, data: bytes = b"") -> bytes:
    """A complete frame: SOH, ``msg_id`` (bit 7 set for a request), its complement, length, data and
    the 16-bit sum, low byte first."""
    if not 0 <= msg_id <= 0xFF or len(data) > 0xFF:
        raise ValueError(f"message id {msg_id} / {len(data)} data bytes do not fit one byte each")
    head = bytes((SOH, msg_id, msg_id ^ 0xFF, len(data))) + data
    return head + (sum(head) & 0xFFFF).to_bytes(2, "little")


def request(msg_id: int, data: bytes = b"") -> MessageFrame:
    """The host's request for message ``msg_id`` (0 or 1 data byte)."""
    return MessageFrame(DEVICE, REQUEST, None, {"id": msg_id, "data": data})


def encode(frame: Frame) -> bytes:
    """The bytes of a frame as the receiver (or, for ``request``, the host) sends them."""
    if frame.kind in nmea_sentences.SENTENCES and isinstance(frame, GpsFrame):
        return nmea_sentences.encode(frame)
    if frame.kind == REQUEST and isinstance(frame, MessageFrame):
        data = bytes(frame.fields.get("data", b""))
        if len(data) > MAX_REQUEST_DATA or not 0 <= frame.fields["id"] < REQUEST_BIT:
            raise ValueError("a request names a message id 0-127 and carries at most one data byte")
        return packet(frame.fields["id"] | REQUEST_BIT, data)
    msg_id = ID_OF.get(frame.kind)
    if msg_id is None:
        raise ValueError(f"superstar2 has no message {frame.kind!r}")
    # the message table gives each kind one frame type: #20 is a GpsFrame, #23 a MessageFrame
    if msg_id == NAV_LLA:
        assert isinstance(frame, GpsFrame), f"{frame.kind} is a GpsFrame"
        return packet(msg_id, CODEC.encode(dataclasses.replace(frame, extra=_nav_wire(frame))))
    if msg_id == MEASUREMENTS:
        assert isinstance(frame, MessageFrame), f"{frame.kind} is a MessageFrame"
        fields = {**frame.fields, "count": len(frame.fields.get("measurements", ()))}
        return packet(msg_id, CODEC.encode(dataclasses.replace(frame, fields=fields)))
    return packet(msg_id, CODEC.encode(frame))


# -- message #20 -----------------------------------------------------------------------------------------
@lru_cache(maxsize=64)
def _midnight(year: int, month: int, day: int) -> float | None:
    """POSIX seconds of a UTC date's midnight, None for a date that does not exist."""
    if not 1970 <= year <= 9999 or not (1 <= month <= 12 and 1 <= day <= calendar.monthrange(year, month)[1]):
        return None
    return float(calendar.timegm((year, month, day, 0, 0, 0)))


def _nav_wire(frame: GpsFrame) -> dict[str, Any]:
    """The raw #20 fields (date, time, bit-packed bytes) of a frame, from its utc, mode and sats and
    the codes kept in ``extra``."""
    ex = frame.extra
    missing = [k for k in _NAV_NEEDS if getattr(frame, k) is None]
    if missing:
        raise ValueError(f"ss2-20 needs {', '.join(missing)}")
    code = ex.get("nav_mode")
    if code is None or _MODES[code & 0x1F] != frame.mode:
        code = CODE_OF_MODE[frame.mode]
    seconds = ex.get("utc_seconds", 0.0)
    if frame.utc is None:
        year, month, day, hour, minute = ex.get("utc_invalid", (0, 0, 0, 0, 0))
    else:
        start = frame.utc - seconds
        if not (math.isfinite(start) and round(start) % 60 == 0 and abs(start - round(start)) < 1e-3):
            start = math.floor(frame.utc / 60.0) * 60.0  # the kept seconds belong to another utc
            seconds = frame.utc - start
        g = time.gmtime(round(start))
        year, month, day, hour, minute = g.tm_year, g.tm_mon, g.tm_mday, g.tm_hour, g.tm_min
    sats = 0 if frame.sats is None else min(frame.sats, 15)
    return {
        "utcHours": hour | ex.get("utc_uncorrected", False) << 5 | ex.get("hours_reserved", 0) << 6,
        "utcMinutes": minute, "utcSeconds": seconds, "utcDay": day, "utcMonth": month, "utcYear": year,
        "navMode": code | ex.get("confidence", 0) << 5, "svsUsed": sats | ex.get("sv_flags", 0) << 4,
        "operatingMode": ex.get("op_mode", 0), "reserved": ex.get("reserved", 0)}


def _decode_nav(buf: bytearray, i: int, t: float | None) -> GpsFrame:
    (hours, minute, sec, day, month, year, lat, lon, alt, speed, track, vn, ve, vu, hfom, vfom, hdop, vdop,
     nav, svs, op_mode, reserved) = _NAV.unpack_from(buf, i + 4)
    hour = hours & 0x1F
    extra = {"utc_uncorrected": bool(hours & 0x20), "hours_reserved": hours >> 6, "utc_seconds": sec,
             "nav_mode": nav & 0x1F, "confidence": nav >> 5, "sv_flags": svs >> 4, "op_mode": op_mode,
             "reserved": reserved}
    midnight = _midnight(year, month, day)
    if midnight is None or hour > 23 or minute > 59 or not 0.0 <= sec < 61.0:
        utc = None
        extra["utc_invalid"] = (year, month, day, hour, minute)
    else:
        utc = midnight + (hour * 3600 + minute * 60) + sec
    return _gps_frame(DEVICE, _KIND20, t, lat, lon, alt, (ve, vn, vu), speed, track, hfom, vfom,
                    hdop * 0.1, vdop * 0.1, None, svs & 0x0F, _MODES[nav & 0x1F], utc, None, None, None,
                    extra)


# -- the stream decoder ----------------------------------------------------------------------------------
class Decoder(StreamDecoder):
    """Incremental decoder of a Superstar II port: binary messages and NMEA sentences, either direction."""

    device = DEVICE
    skips_line_ends = True

    def _find_start(self, buf: bytearray, i: int) -> int:
        if buf[i] == SOH or buf[i] == _DOLLAR:
            return i
        m = _START.search(buf, i)
        return -1 if m is None else m.start()

    def _read(self, buf: bytearray, i: int, t: float | None) -> tuple[int, Frame | None]:
        if buf[i] == _DOLLAR:
            return self._read_sentence(buf, i, t)
        avail = len(buf) - i
        if avail < 4:
            if avail == 3 and buf[i + 1] ^ buf[i + 2] != 0xFF:
                return BAD, None
            return NEED_MORE, None
        msg_id = buf[i + 1]
        if buf[i + 2] ^ msg_id != 0xFF:
            return BAD, None
        n = buf[i + 3]
        if not self._length_ok(msg_id, n):
            self.stats.count("bad_length")
            return BAD, None
        end = i + n + 6
        if len(buf) < end:
            return NEED_MORE, None
        head = buf[i:end - 2]
        total = (zlib.adler32(head) & 0xFFFF) - 1 if n <= _ADLER_SAFE - 4 else sum(head) & 0xFFFF
        if total != buf[end - 2] | buf[end - 1] << 8:
            self.stats.checksum_errors += 1
            return BAD, None
        if msg_id == NAV_LLA:
            return n + 6, _decode_nav(buf, i, t)
        if msg_id & REQUEST_BIT:
            return n + 6, MessageFrame(DEVICE, REQUEST, t, {"id": msg_id & 0x7F, "data": bytes(head[4:])})
        kind = KIND.get(msg_id)
        if kind is None:
            self.stats.unknown_messages += 1
            return n + 6, None
        if msg_id == MEASUREMENTS and head[6] * MEASUREMENT_SIZE + MEASUREMENT_HEADER != n:
            self.stats.count("bad_length")
            return BAD, None
        return n + 6, CODEC.decode(kind, head[4:], t)

    @staticmethod
    def _length_ok(msg_id: int, n: int) -> bool:
        if msg_id & REQUEST_BIT:
            return n <= MAX_REQUEST_DATA
        fixed = DATA_LENGTH.get(msg_id)
        if fixed is not None:
            return n == fixed
        if msg_id == MEASUREMENTS:
            return n >= MEASUREMENT_HEADER and (n - MEASUREMENT_HEADER) % MEASUREMENT_SIZE == 0
        return True  # unknown message: the checksum decides, then it is counted and skipped

    def _read_sentence(self, buf: bytearray, i: int, t: float | None) -> tuple[int, Frame | None]:
        n, fields = nmea.read(buf, i)
        if fields is None:
            if n == nmea.BAD_CHECKSUM:
                self.stats.checksum_errors += 1
                return BAD, None
            return n, None
        try:
            frame = nmea_sentences.decode(fields, t, DEVICE)
        except (ValueError, IndexError):
            self.stats.count("bad_sentence")
            return BAD, None
        if frame is None:
            self.stats.unknown_messages += 1
        return n, frame
