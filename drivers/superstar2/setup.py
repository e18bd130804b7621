"""The Superstar II's set-up plan: ping (request #45, the version), then request #20 at the rate."""

from __future__ import annotations

from drivers.frames import Frame, MessageFrame
from drivers.setup import Command, Plan, Reply
from drivers.superstar2.codec import Decoder, encode, request
from drivers.superstar2.messages import ACK, KIND, NAV_LLA, VERSION


def ack(msg_id: int, also: str | None = None) -> Reply:
    """#126 naming ``msg_id``: its second data byte 0 is accepted, anything else refused (the
    simulator's reading of the undocumented ACK); or the message ``also`` itself."""
    def test(f: Frame) -> bool | None:
        if isinstance(f, MessageFrame) and f.kind == KIND[ACK]:
            data = bytes(f.fields.get("data", b""))
            if data[:1] == bytes([msg_id]):
                return len(data) < 2 or data[1] == 0
        if also is not None and f.kind == also:
            return True
        return None
    return test


def interval(rate_hz: float) -> bytes:
    """The request's data: none for the receiver's default 1 Hz (gpsd's form), else the output interval
    in whole seconds (assumed); ValueError for a rate it cannot send at."""
    if abs(rate_hz - 1.0) < 1e-9:
        return b""
    period = 1.0 / rate_hz
    if rate_hz > 1.0 or abs(period - round(period)) > 1e-6 or not 1 <= round(period) <= 60:
        raise ValueError(f"the Superstar II sends #20 at 1 Hz or every 2-60 s, not {rate_hz:g} Hz")
    return bytes([round(period)])


def configure(rate_hz: float) -> list[Command]:
    req = request(NAV_LLA, interval(rate_hz))
    return [Command(f"request #20 at {rate_hz:g} Hz", encode(req), ack(NAV_LLA))]


PLAN = Plan("superstar2", (19200, 9600, 4800, 38400, 57600, 115200), 1.3,
            Command("ping (request #45, version)", encode(request(VERSION)), ack(VERSION, KIND[VERSION])),
            configure, Decoder)


def check_rate(rate_hz: float) -> None:
    """ValueError when the device cannot run at ``rate_hz``."""
    interval(rate_hz)
