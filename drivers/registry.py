"""One registry of the serial devices navhil speaks: per device everything the rest of the program needs
of it (decoder and encoder, default baud, the rig's rate, its table in the logger's configuration and
its command-line flag, the frame type it streams, its set-up plan and how a dump of it is timed).

Adding a device is a folder ``drivers/<name>/`` (``Decoder``, ``encode``; ``setup.py`` with ``PLAN`` and
``check_rate`` for the logger) and one ``Device`` line here, or ``register(Device(...))`` at run time
(a test's fake device). The device's modules are imported only when asked for, so importing the
registry stays cheap.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING

from drivers.errors import DriverError
from drivers.frames import Frame, GpsFrame, HeadingFrame, ImuFrame
from drivers.stream import StreamDecoder

if TYPE_CHECKING:
    from drivers.setup import Plan


# -- how a dump without times is timed (interpreted by tools.capture.dumps.raw.Retimer) ------------------
@dataclass(frozen=True)
class ByCounter:
    """Each frame's packet counter (its ``seq``) at ``rate_hz`` counts a second, wrapping at ``modulus``."""

    rate_hz: float
    modulus: int
    what: str = "packet counter"


@dataclass(frozen=True)
class ByUtc:
    """The UTC of the device's fixes (``GpsFrame.utc``, or its time of day on the last fix's date)."""


@dataclass(frozen=True)
class ByRate:
    """The device's frames (of its ``frame`` type) one every 1 / ``rate_hz`` s: it sends no time tag.
    ``what``: one such frame, in words; ``why``: what the placement costs, for the capture's metadata."""

    rate_hz: float
    what: str = "frame"
    why: str = "the device has no counter, so a lost one shifts the ones after it"


DumpTiming = ByCounter | ByUtc | ByRate


class UnknownDevice(DriverError):
    pass


class NotSupported(DriverError):
    """The registry lists the device but not what was asked of it (a set-up plan, a dump timing)."""


@dataclass(frozen=True)
class Device:
    """``module``: where ``Decoder(baud)`` and ``encode(frame)`` are; ``baud``: the rig's default line
    rate; ``rate_hz``: the rate the rig runs it at; ``table``: its table in the logger's configuration
    file and its command-line flag (``--imu``, ``--imu-baud``); ``frame``: the frame type it streams;
    ``setup``: the module with its set-up plan ``PLAN`` and ``check_rate(rate_hz)`` (None: it cannot be
    set up); ``dump_timing``: how a raw dump of it is timed (None: by byte offset at the baud alone);
    ``batch``: the module whose ``Decoder(baud)`` decodes whole inputs at once with the same frames and
    statistics as the streaming one (None: the streaming decoder serves both)."""

    name: str
    module: str
    baud: int
    description: str
    rate_hz: float | None = None
    table: str | None = None
    frame: type[Frame] | None = None
    setup: str | None = None
    dump_timing: DumpTiming | None = None
    batch: str | None = None

    def _module(self) -> ModuleType:
        return importlib.import_module(self.module)

    def decoder(self, baud: int | None = None) -> StreamDecoder:
        decoder: StreamDecoder = self._module().Decoder(baud or self.baud)
        return decoder

    def batch_decoder(self, baud: int | None = None) -> StreamDecoder:
        """A decoder for whole inputs (a dump, a capture's raw channel): the same frames, times and
        statistics as ``decoder``, fastest fed in big pieces. The live logger keeps ``decoder``."""
        if self.batch is None:
            return self.decoder(baud)
        decoder: StreamDecoder = importlib.import_module(self.batch).Decoder(baud or self.baud)
        return decoder

    @property
    def encode(self) -> Callable[[Frame], bytes]:
        encode: Callable[[Frame], bytes] = self._module().encode
        return encode

    def _setup(self) -> ModuleType:
        if self.setup is None:
            raise NotSupported(f"{self.name}: the registry gives no set-up plan: record it with --no-setup")
        return importlib.import_module(self.setup)

    @property
    def plan(self) -> Plan:
        """How the logger finds and configures it (``drivers.setup.Plan``); NotSupported without one."""
        plan: Plan = self._setup().PLAN
        return plan

    def check_rate(self, rate_hz: float) -> None:
        """ValueError when the device cannot run at ``rate_hz``; a device without a set-up plan is not
        configured, so any rate stands."""
        if self.setup is not None:
            self._setup().check_rate(rate_hz)

    def timing(self) -> DumpTiming:
        """How a raw dump of it is timed; NotSupported when the registry does not say."""
        if self.dump_timing is None:
            raise NotSupported(f"{self.name}: the registry gives no timing for its dumps (no --rate)")
        return self.dump_timing


IMU_COUNTER_MODULUS = 1 << 16  # the S1/S2 packet counter is 16 bits

DEVICES = {d.name: d for d in (
    Device("imu440", "drivers.imu440", 115200, "MEMSIC IMU-440 (0x5555 packets)", 100.0, "imu", ImuFrame,
           "drivers.imu440.setup", ByCounter(100.0, IMU_COUNTER_MODULUS, "S1/S2 packet counter"),
           "drivers.imu440.batch"),
    Device("superstar2", "drivers.superstar2", 19200, "NovAtel Superstar II (binary and NMEA)", 1.0, "gps",
           GpsFrame, "drivers.superstar2.setup", ByUtc(), "drivers.superstar2.batch"),
    Device("kvh", "drivers.kvh", 4800, "KVH C100 compass (NMEA heading sentences)", 10.0, "compass",
           HeadingFrame, "drivers.kvh.setup",
           ByRate(10.0, "heading", "the C100 has no counter, so a lost sentence shifts the ones after it"),
           "drivers.kvh.batch"),
)}


def get(name: str) -> Device:
    try:
        return DEVICES[name]
    except KeyError:
        raise UnknownDevice(f"unknown device {name!r} (known: {', '.join(DEVICES)})") from None


def register(device: Device) -> Device:
    """Add ``device`` (or replace the one of its name); ``unregister`` takes it out again."""
    DEVICES[device.name] = device
    return device


def unregister(name: str) -> None:
    DEVICES.pop(name, None)


def serial_devices() -> dict[str, Device]:
    """The devices the logger can record from a serial port: those with a configuration table."""
    return {n: d for n, d in DEVICES.items() if d.table is not None}
