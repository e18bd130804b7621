"""Framing of the 440 series: ``55 55 | type(2) | N | payload(N) | CRC16 (MSB first)``.

The decoder validates the CRC and the packet's length for its type, drops one byte and rescans on any
failure (a payload may contain 0x55 0x55), watches the S1/S2 packet counter for lost packets and
wraps, and also takes the host's bare ``UUPK`` ping.
"""

from __future__ import annotations

from drivers.binary import TableCodec
from drivers.clock import counter_step
from drivers.frames import Frame, MessageFrame
from drivers.imu440.crc import crc16
from drivers.imu440.messages import FIXED_LENGTH, KIND_OF, MESSAGES, MIN_LENGTH, TYPE_BYTES
from drivers.stream import BAD, NEED_MORE, StreamDecoder

DEVICE = "imu440"
PREAMBLE = b"UU"
BARE_PING = b"UUPK"
CODEC = TableCodec(DEVICE, MESSAGES, big_endian=True)
COUNTED = ("S1", "S2")  # packets that carry the output counter
COUNTER_MODULUS = 1 << 16  # the counter is a U2: it wraps from 65535 to 0


def packet(kind: str, payload: bytes = b"") -> bytes:
    """A complete framed packet of ``kind`` with ``payload``."""
    if len(payload) > 255:
        raise ValueError(f"{kind} payload of {len(payload)} bytes does not fit the length byte")
    body = TYPE_BYTES[kind] + bytes([len(payload)]) + payload
    return PREAMBLE + body + crc16(body).to_bytes(2, "big")


def encode(frame: Frame) -> bytes:
    """The bytes of a frame as the device (or host) sends them."""
    if frame.kind not in TYPE_BYTES:
        raise ValueError(f"imu440 has no packet {frame.kind!r}")
    if isinstance(frame, MessageFrame) and frame.kind == "PK" and frame.fields.get("bare"):
        return BARE_PING
    return packet(frame.kind, CODEC.encode(frame))


def bare_ping(t: float | None) -> MessageFrame:
    return MessageFrame(DEVICE, "PK", t, {"bare": True})


class Decoder(StreamDecoder):
    """Incremental decoder of a 440-series byte stream (either direction).

    ``bare_ping`` also accepts the host's unframed ``UUPK``. It has no length and no CRC, so a damaged
    framed ping looks just like it: only the unit's side of the line (the simulated firmware), which
    must answer it, should accept it.
    """

    device = DEVICE

    def __init__(self, baud: int | None = None, bare_ping: bool = False) -> None:
        super().__init__(baud)
        self.bare_ping = bare_ping
        self._last_seq: dict[str, int] = {}

    def _find_start(self, buf: bytearray, i: int) -> int:
        j = buf.find(PREAMBLE, i)
        if j < 0:
            # keep a trailing 0x55: it may be the first half of a preamble
            return len(buf) - 1 if buf.endswith(b"U") and len(buf) - 1 >= i else -1
        return j

    def _read(self, buf: bytearray, i: int, t: float | None) -> tuple[int, Frame | None]:
        avail = len(buf) - i
        if avail < 5:
            return NEED_MORE, None  # for "UUPK": framed ping or bare one, the next byte (or idle()) tells
        if self.bare_ping and buf[i + 2:i + 4] == b"PK" and buf[i + 4] != 0:
            return 4, bare_ping(t)
        n = buf[i + 4]
        if avail < n + 7:
            return NEED_MORE, None
        body = memoryview(buf)[i + 2:i + 5 + n]
        crc_ok = crc16(body) == (buf[i + 5 + n] << 8 | buf[i + 6 + n])
        body.release()
        if not crc_ok:
            self.stats.checksum_errors += 1
            return BAD, None
        kind = KIND_OF.get(bytes(buf[i + 2:i + 4]))
        if kind is None:
            self.stats.unknown_messages += 1
            return n + 7, None
        if n != FIXED_LENGTH.get(kind, n) or n < MIN_LENGTH.get(kind, 0):
            self.stats.count("bad_length")
            return BAD, None
        try:
            frame = CODEC.decode(kind, buf[i + 5:i + 5 + n], t)
        except (ValueError, IndexError):
            self.stats.count("bad_payload")
            return BAD, None
        if kind in COUNTED:
            self._check_counter(kind, frame.seq)
        return n + 7, frame

    def idle(self, t: float | None = None) -> list[Frame]:
        """The line has gone quiet: a lone ``UUPK`` left in the buffer is the bare ping."""
        if self.bare_ping and bytes(self._buf) == BARE_PING:
            t0 = self._time_at(0)
            self._buf.clear()
            self._base += 4
            self.stats.frames += 1
            return [bare_ping(t0)]
        return []

    def _check_counter(self, kind: str, seq: int) -> None:
        last = self._last_seq.get(kind)
        self._last_seq[kind] = seq
        if last is None:
            return
        step = counter_step(last, seq, COUNTER_MODULUS)
        if step is None:
            self.stats.count("counter_resets")  # went backwards: the unit restarted (SR)
            return
        if seq < last:
            self.stats.count("counter_wraps")
        if step == 0:
            self.stats.count("counter_repeats")
        elif step > 1:
            self.stats.count("packets_lost", step - 1)
