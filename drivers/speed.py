"""The vehicle's speed from its CAN bus, three ways: J1939 CCVS1, a signal of the car's own DBC, or OBD-II.

A ``SpeedSource`` turns each received CAN message (and the frames the J1939 decoder made of it) into the
speed frames the navigator's wheel-speed aid takes: a ``MessageFrame`` whose ``fields["wheel_speed"]``
is m/s and ``t`` the message's receive time. The live recorder calls ``frames`` per message as they
arrive and ``navhil evaluate`` calls it per message of a capture's ``/can/raw``, so both hand the
navigator the same frames.

- ``ccvs1`` (trucks and buses, the default): the J1939 decoder's CCVS1 frames (PGN 65265, SPN 84,
  1/256 km/h) from any source address, passed on as they are.
- ``dbc``: one signal of one message of a DBC file (cantools), at the message's frame id; its unit from
  the DBC (``km/h``, ``kph``, ``m/s``, ``mph``) unless given. A value outside the signal's range in the
  DBC is the sender's "not available" and gives no speed.
- ``obd2``: PID 0x0D (vehicle speed, 1 km/h) in the responses of ISO 15765-4 11-bit ids 0x7E8-0x7EF
  (single frame: length, 0x41, 0x0D, km/h). A car answers only when asked: ``request()`` is the
  functional request on 0x7DF that the logger sends at a set rate.

A DBC that does not load, or a message or signal not in it, raises ``SpeedSourceError`` (one line).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import can
import cantools

from drivers.frames import Frame, MessageFrame

CCVS1 = "CCVS1"  # the J1939 decoder's kind of the wheel-based vehicle speed
SPEED_KIND = "vehicle-speed"  # the kind of a speed frame from a DBC signal or OBD-II
SOURCES = ("ccvs1", "dbc", "obd2")
UNITS = {"km/h": 1.0 / 3.6, "kph": 1.0 / 3.6, "kmh": 1.0 / 3.6, "m/s": 1.0, "mph": 0.44704}
OBD2_REQUEST = 0x7DF  # the functional request id of ISO 15765-4 (11-bit)
OBD2_RESPONSES = range(0x7E8, 0x7F0)  # the physical response ids of up to eight ECUs
OBD2_SPEED_PID = 0x0D


class SpeedSourceError(ValueError):
    """A speed source that cannot be used as configured (one line)."""


class SpeedSource(Protocol):
    """Where the vehicle's speed comes from on the bus."""

    name: str

    def frames(self, msg: can.Message, decoded: Sequence[Frame]) -> list[MessageFrame]:
        """The speed frames in one received message (``decoded``: what the J1939 decoder made of it)."""
        ...

    def describe(self) -> str: ...


def is_speed(frame: Frame) -> bool:
    """A frame a speed source gives (CCVS1, or a DBC / OBD-II speed) with a speed in it."""
    return (type(frame) is MessageFrame and frame.kind in (CCVS1, SPEED_KIND)
            and frame.fields.get("wheel_speed") is not None)


class Ccvs1Speed:
    """J1939 CCVS1's wheel-based vehicle speed, as the J1939 decoder gives it."""

    name = "ccvs1"

    def frames(self, msg: can.Message, decoded: Sequence[Frame]) -> list[MessageFrame]:
        return [f for f in decoded if type(f) is MessageFrame and f.kind == CCVS1]

    def describe(self) -> str:
        return "J1939 CCVS1 (PGN 65265, SPN 84)"


class DbcSpeed:
    """One signal of one message of a car's DBC."""

    name = "dbc"

    def __init__(self, path: str | Path, message: str, signal: str, unit: str | None = None) -> None:
        self.path = Path(path)
        try:
            db = cantools.database.load_file(self.path, strict=False)
        except OSError as e:
            raise SpeedSourceError(f"cannot read the DBC {self.path}: {e.strerror}") from None
        except Exception as e:  # cantools raises its own parse errors (and ValueError, UnicodeError...)
            text = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise SpeedSourceError(f"{self.path} does not parse as a DBC: {text[:200]}") from None
        if not isinstance(db, cantools.database.can.Database):
            raise SpeedSourceError(f"{self.path} is not a CAN database (DBC)")
        try:
            self.message = db.get_message_by_name(message)
        except KeyError:
            names = ", ".join(sorted(m.name for m in db.messages)[:20]) or "none"
            raise SpeedSourceError(f"{self.path} has no message {message!r} (messages: {names})") from None
        try:
            self.signal = self.message.get_signal_by_name(signal)
        except KeyError:
            names = ", ".join(s.name for s in self.message.signals) or "none"
            raise SpeedSourceError(f"message {message} of {self.path} has no signal {signal!r} "
                                   f"(signals: {names})") from None
        unit_name = unit if unit is not None else (self.signal.unit or "")
        if unit_name.strip().lower() not in UNITS:
            raise SpeedSourceError(f"signal {signal} of {self.path}: unit {unit_name!r} is not a speed "
                                   f"(known: {', '.join(UNITS)}); give unit = ... in [odometer]")
        self.scale = UNITS[unit_name.strip().lower()]
        self.frame_id = self.message.frame_id
        self.extended = self.message.is_extended_frame
        self.device = f"dbc:{self.message.name}"
        self.ignored = 0  # messages at the frame id that were too short to hold the signal

    def frames(self, msg: can.Message, decoded: Sequence[Frame]) -> list[MessageFrame]:
        if (msg.arbitration_id != self.frame_id or bool(msg.is_extended_id) != self.extended
                or msg.is_error_frame or msg.is_remote_frame):
            return []
        data = bytes(msg.data)
        if len(data) < self.message.length:
            self.ignored += 1
            return []
        values = self.message.decode(data[:self.message.length], decode_choices=False)
        assert isinstance(values, dict), "a speed message is no container message"
        v = values.get(self.signal.name)
        if not isinstance(v, int | float) or not math.isfinite(v):
            return []
        lo, hi = self.signal.minimum, self.signal.maximum
        speed = None if (lo is not None and v < lo) or (hi is not None and v > hi) else float(v) * self.scale
        return [MessageFrame(self.device, SPEED_KIND, msg.timestamp, {"wheel_speed": speed})]

    def describe(self) -> str:
        return f"{self.signal.name} of {self.message.name} in {self.path.name}"


class Obd2Speed:
    """OBD-II PID 0x0D in the 11-bit responses; ``request()`` asks for it."""

    name = "obd2"

    def frames(self, msg: can.Message, decoded: Sequence[Frame]) -> list[MessageFrame]:
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            return []
        if msg.arbitration_id not in OBD2_RESPONSES:
            return []
        d = bytes(msg.data)
        # single frame: PCI 0x0N (N data bytes), service 0x01 + 0x40, the PID, then its data byte A
        if len(d) < 4 or d[0] >> 4 != 0 or (d[0] & 0x0F) < 3 or d[1] != 0x41 or d[2] != OBD2_SPEED_PID:
            return []
        return [MessageFrame(f"obd2:{msg.arbitration_id:#05x}", SPEED_KIND, msg.timestamp,
                             {"wheel_speed": d[3] / 3.6})]

    @staticmethod
    def request() -> can.Message:
        """The functional request for the vehicle speed (service 0x01, PID 0x0D), padded to 8 bytes."""
        return can.Message(arbitration_id=OBD2_REQUEST, is_extended_id=False,
                           data=bytes([0x02, 0x01, OBD2_SPEED_PID, 0x55, 0x55, 0x55, 0x55, 0x55]))

    def describe(self) -> str:
        return "OBD-II PID 0x0D (responses 0x7E8-0x7EF)"


def response(speed_kmh: int, ecu: int = 0x7E8, t: float = 0.0) -> can.Message:
    """An engine ECU's answer to ``Obd2Speed.request`` (for simulations and tests)."""
    if not 0 <= speed_kmh <= 255:
        raise ValueError(f"OBD-II speed is one byte of km/h, not {speed_kmh}")
    return can.Message(arbitration_id=ecu, is_extended_id=False, timestamp=t,
                       data=bytes([0x03, 0x41, OBD2_SPEED_PID, speed_kmh, 0xAA, 0xAA, 0xAA, 0xAA]))


def make(settings: Mapping[str, Any] | None, base: Path | None = None) -> SpeedSource:
    """The source an ``[odometer]`` table describes (None or empty: CCVS1). ``dbc`` is relative to
    ``base`` (the configuration file's folder) unless absolute."""
    settings = settings or {}
    source = settings.get("source", "ccvs1")
    if source == "ccvs1":
        return Ccvs1Speed()
    if source == "obd2":
        return Obd2Speed()
    if source == "dbc":
        missing = [k for k in ("dbc", "message", "signal") if k not in settings]
        if missing:
            raise SpeedSourceError(f"source = \"dbc\" needs {', '.join(missing)}")
        path = Path(settings["dbc"])
        if base is not None and not path.is_absolute():
            path = base / path
        return DbcSpeed(path, settings["message"], settings["signal"], settings.get("unit"))
    raise SpeedSourceError(f"source must be one of {', '.join(SOURCES)}, not {source!r}")
