"""The IMU-440's set-up plan: ping (PK), then S1 at the rate by the divider (SF) and read back (GF)."""

from __future__ import annotations

from drivers.frames import Frame, MessageFrame
from drivers.imu440.codec import Decoder, encode, packet
from drivers.imu440.messages import BASE_RATE, FIELD_PACKET_TYPE, FIELD_RATE_DIVIDER, RATE_DIVIDERS
from drivers.setup import Command, Plan

S1 = int.from_bytes(b"S1", "big")


def _ping(f: Frame) -> bool | None:
    return True if f.kind == "PK" else None


def rate_divider(rate_hz: float) -> int:
    """The IMU-440's rate divider for ``rate_hz`` (100 Hz / divider); ValueError for another rate."""
    streaming = [d for d in RATE_DIVIDERS if d]
    for d in streaming:
        if abs(BASE_RATE / d - rate_hz) < 1e-6:
            return d
    rates = ", ".join(f"{BASE_RATE / d:g}" for d in streaming)
    raise ValueError(f"the IMU-440 runs at {rates} Hz, not {rate_hz:g}")


def configure(rate_hz: float) -> list[Command]:
    # the divider first, then the packet type
    wanted = ((FIELD_RATE_DIVIDER, rate_divider(rate_hz)), (FIELD_PACKET_TYPE, S1))
    ids = tuple(fid for fid, _ in wanted)

    def set_ok(f: Frame) -> bool | None:
        if not isinstance(f, MessageFrame):
            return None
        if f.kind == "SF":
            return tuple(f.fields.get("ids", ())) == ids
        return False if f.kind == "NAK" and f.fields.get("type") == "SF" else None

    def read_back(f: Frame) -> bool | None:
        if not isinstance(f, MessageFrame):
            return None
        if f.kind == "GF":
            return tuple(f.fields.get("settings", ())) == wanted
        return False if f.kind == "NAK" and f.fields.get("type") == "GF" else None

    sf = MessageFrame("imu440", "SF", None, {"settings": wanted})
    gf = MessageFrame("imu440", "GF", None, {"ids": ids})
    return [Command(f"set S1 at {rate_hz:g} Hz (SF)", encode(sf), set_ok),
            Command("read back (GF)", encode(gf), read_back)]


PLAN = Plan("imu440", (38400, 115200, 57600, 19200, 9600), 0.5,
            Command("ping (PK)", packet("PK"), _ping), configure, Decoder)


def check_rate(rate_hz: float) -> None:
    """ValueError when the device cannot run at ``rate_hz``."""
    rate_divider(rate_hz)
