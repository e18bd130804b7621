"""What every simulated device shares: reading the host's commands, and a serial line that is busy while
a packet is on it.

A device is a state machine over simulated sensor data. ``handle(data, t)`` takes one burst of host
bytes (arriving at simulation time ``t`` s, the line then quiet) and returns the device's whole answer;
``output(t0, t1)`` returns what the device streams in ``[t0, t1)`` at its current configuration, as
``(t_first_byte, bytes)`` per device write. Calls must go forward in time (``output`` windows do not
overlap), the way the firmware's own clock does.

Line occupancy: 8N1, 10 bits a byte. A packet due while the previous one is still on the line is not
sent (its counter, where it has one, still advances, so a host sees the loss) [ASSUMPTION: the 440 and
C100 manuals do not say what the firmware does when its rate exceeds the line; dropping is what small
firmware with one transmit buffer does].
"""

from __future__ import annotations

from typing import Any

from drivers.frames import Frame
from drivers.stream import StreamDecoder

Schedule = list[tuple[float, bytes]]


class SimDevice:
    """Base of the simulated devices: subclasses set ``name`` (the drivers.registry name), build
    ``self._rx`` (the drivers decoder of the host's side of the line) and implement ``_command`` and
    ``_due``."""

    name = ""

    def __init__(self, baud: int, rx: StreamDecoder) -> None:
        self.baud = baud
        self._rx = rx
        self._line_free = float("-inf")
        self.dropped = 0  # packets not sent because the line was still busy

    @property
    def settings(self) -> dict[str, Any]:
        """The configuration as plain values (for a capture's metadata)."""
        raise NotImplementedError

    def handle(self, data: bytes, t: float) -> bytes:
        """The device's answer to ``data`` from the host, received at ``t`` (s); the line is quiet after
        it. Bytes that do not make a whole command yet are kept for the next call."""
        frames = self._rx.feed(data, t) + self._quiet(t)
        return b"".join(self._command(f, t) for f in frames)

    def output(self, t0: float, t1: float) -> Schedule:
        """What the device streams with its first byte in ``[t0, t1)`` (s), one entry per write."""
        out: Schedule = []
        byte_time = 10.0 / self.baud
        for t, data in self._due(t0, t1):
            if t < self._line_free:
                self.dropped += 1
                continue
            out.append((t, data))
            self._line_free = t + len(data) * byte_time
        return out

    def line_busy(self, t: float, data: bytes) -> None:
        """Bytes the caller sent at ``t`` outside ``output`` (a command reply) occupy the line too."""
        self._line_free = max(self._line_free, t) + len(data) * 10.0 / self.baud

    # -- per device ------------------------------------------------------------------------------------
    def _quiet(self, t: float) -> list[Frame]:
        """Frames that only a quiet line completes (the IMU-440's bare ping)."""
        return []

    def _command(self, frame: Frame, t: float) -> bytes:
        raise NotImplementedError

    def _due(self, t0: float, t1: float) -> Schedule:
        raise NotImplementedError
