"""The KVH C100's set-up plan: ping (=t,0, which also selects NMEA output), then =t,0 and =r at the rate;
the compass answers every good command with ``>``."""

from __future__ import annotations

from drivers.frames import Frame, MessageFrame
from drivers.kvh.codec import Decoder, encode
from drivers.kvh.sentences import ACK
from drivers.setup import Command, Plan
from drivers.stream import StreamDecoder


def command(kind: str, value: object) -> bytes:
    """The bytes of host command ``kind`` (``=t``, ``=r``, ``=b``) with ``value``."""
    key = {"=t": "output", "=r": "messages_per_minute", "=b": "baud"}[kind]
    return encode(MessageFrame("kvh", kind, None, {key: value}))


def _ack(f: Frame) -> bool | None:
    return True if f.kind == ACK and isinstance(f, MessageFrame) else None


def messages_per_minute(rate_hz: float) -> int:
    """``=r``'s value for ``rate_hz`` (the C100 measures 10 times a second); ValueError for another rate."""
    n = round(rate_hz * 60)
    if not 0 < rate_hz <= 10.0 or abs(n - rate_hz * 60) > 1e-6:
        raise ValueError(f"the KVH compass sends 0.1-10 Hz in whole messages per minute, not {rate_hz:g}")
    return n


def configure(rate_hz: float) -> list[Command]:
    n = messages_per_minute(rate_hz)
    return [Command("NMEA output, $HCHDM (=t,0)", command("=t", "nmea"), _ack),
            Command(f"{rate_hz:g} Hz (=r,{n})", command("=r", n), _ack)]


def _decoder(baud: int) -> StreamDecoder:
    return Decoder(baud, replies=True)  # the ``>`` answers are frames too


PLAN = Plan("kvh", (4800, 9600), 0.5, Command("ping (=t,0)", command("=t", "nmea"), _ack), configure,
            _decoder)


def check_rate(rate_hz: float) -> None:
    """ValueError when the device cannot run at ``rate_hz``."""
    messages_per_minute(rate_hz)
