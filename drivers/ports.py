"""One way in for ports: a pyserial URL (``/dev/ttyUSB0``, a pty path, ``socket://host:port``,
``loop://``) or a python-can bus spec, and a reader that stamps each read with the arrival time of its
first byte.

The stamp is the gateway clock when the read returned minus the time the bytes took on the line at the
port's baud (10 bits a byte, 8N1), and never earlier than the end of the previous read, when the port
was found empty.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator

import can
import serial

from drivers.errors import DriverError

Clock = Callable[[], float]


class PortError(DriverError):
    """A port that cannot be opened or has gone away."""


def open_serial(url: str, baud: int, timeout: float = 0.05) -> serial.SerialBase:
    """Open a serial port or pyserial URL at ``baud``, 8N1, raw."""
    try:
        return serial.serial_for_url(url, baudrate=baud, bytesize=8, parity="N", stopbits=1,
                                     timeout=timeout, exclusive=None if "://" in url else True)
    except (serial.SerialException, OSError, ValueError) as e:
        raise PortError(f"cannot open {url}: {_reason(e)}") from None


def _reason(e: Exception) -> str:
    text = str(e.args[1] if isinstance(e, OSError) and len(e.args) > 1 else e)
    return text.splitlines()[0] if text else type(e).__name__


class TimedReader:
    """Reads what a port has and says when its first byte arrived (seconds on ``clock``)."""

    def __init__(self, port: serial.SerialBase, baud: int | None = None, clock: Clock = time.monotonic,
                 max_read: int = 4096) -> None:
        self.port = port
        baud = baud or port.baudrate
        self.byte_time = 10.0 / baud if baud else 0.0
        self.clock = clock
        self.max_read = max_read
        self._last_empty = clock()
        self._line_free = -math.inf  # when the previous read's bytes were through the line (s)

    def read(self) -> tuple[bytes, float]:
        """Block up to the port's timeout for data; return (bytes, arrival time of the first byte).
        Empty bytes when nothing came. Raises PortError when the port has gone away."""
        try:
            first = self.port.read(1)
            if not first:
                self._last_empty = self.clock()
                return b"", self._last_empty
            waiting = self.port.in_waiting
            rest = self.port.read(min(waiting, self.max_read - 1)) if waiting else b""
        except (serial.SerialException, OSError) as e:
            raise PortError(f"{self.port.name}: {_reason(e)}") from None
        now = self.clock()
        data = first + rest
        # A read that waited (a busy thread, the GIL) holds more bytes, and "read time minus line time"
        # can then fall before the previous read's bytes were through; its first byte came after them.
        t_first = max(now - len(data) * self.byte_time, self._last_empty, self._line_free)
        self._line_free = t_first + len(data) * self.byte_time
        if not waiting:
            self._last_empty = now  # the port was drained by this read
        return data, t_first

    def chunks(self, until: float | None = None) -> Iterator[tuple[bytes, float]]:
        """Each non-empty read as (bytes, arrival time of the first byte), until ``clock`` passes
        ``until`` (forever when None); the caller stops early by leaving the loop."""
        while until is None or self.clock() < until:
            data, t = self.read()
            if data:
                yield data, t


def open_can(spec: str, receive_own_messages: bool = False) -> can.BusABC:
    """Open a python-can bus from ``INTERFACE:CHANNEL[@BITRATE]``: ``virtual:rig``,
    ``slcan:/dev/pts/3@500000``, ``socketcan:vcan0``, ``serial:/dev/ttyUSB1``.

    python-can's ``udp_multicast`` is refused: it sends to multicast groups beyond this machine.
    """
    interface, sep, rest = spec.partition(":")
    if not sep or not rest:
        raise PortError(f"bad CAN bus spec {spec!r}: expected INTERFACE:CHANNEL[@BITRATE]")
    if interface == "udp_multicast":
        raise PortError("udp_multicast is not allowed: it sends beyond this machine; use slcan over a pty")
    channel, _, bitrate = rest.partition("@")
    kwargs: dict = {"receive_own_messages": receive_own_messages}
    if bitrate:
        try:
            kwargs["bitrate"] = int(bitrate)
        except ValueError:
            raise PortError(f"bad CAN bitrate {bitrate!r} in {spec!r}") from None
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as e:
        raise PortError(f"cannot open CAN bus {spec}: {_reason(e)}") from None
