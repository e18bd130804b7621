"""One registry of the devices navhil speaks: name -> decoder class, encoder and default baud."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

from drivers.errors import DriverError
from drivers.frames import Frame
from drivers.stream import StreamDecoder


@dataclass(frozen=True)
class Device:
    name: str
    module: str
    baud: int  # the rig's default line rate (see docs/devices.md#defaults for why)
    description: str

    def decoder(self, baud: int | None = None) -> StreamDecoder:
        return importlib.import_module(self.module).Decoder(baud or self.baud)

    @property
    def encode(self) -> Callable[[Frame], bytes]:
        return importlib.import_module(self.module).encode


DEVICES = {d.name: d for d in (
    Device("imu440", "drivers.imu440", 115200, "MEMSIC IMU-440 (0x5555 packets)"),
    Device("superstar2", "drivers.superstar2", 19200, "NovAtel Superstar II (binary and NMEA)"),
    Device("kvh", "drivers.kvh", 4800, "KVH C100 compass (NMEA heading sentences)"),
)}


class UnknownDevice(DriverError):
    pass


def get(name: str) -> Device:
    try:
        return DEVICES[name]
    except KeyError:
        raise UnknownDevice(f"unknown device {name!r} (known: {', '.join(DEVICES)})") from None
