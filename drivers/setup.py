"""The device-independent parts of a set-up plan: how the host finds and configures one kind of device.

A plan is a table per device (``drivers/<device>/setup.py``): the bauds to try, how long to listen, the
ping, and the configuration commands for a rate, each command with the test of a reply frame. The
engine that runs a plan over a port is ``tools.logger.device_setup``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from drivers.frames import Frame
from drivers.stream import StreamDecoder

# A reply test: True is the answer hoped for, False a refusal (a NAK, a refusing ACK, a read-back that
# differs), None a frame that says nothing about this command.
Reply = Callable[[Frame], bool | None]


class Link(Protocol):
    """The port as setup sees it: every read also goes into the capture (the recorder's reader)."""

    def send(self, data: bytes) -> None: ...

    def read(self) -> tuple[bytes, float]: ...

    def set_baud(self, baud: int) -> None: ...

    def clock(self) -> float: ...


@dataclass(frozen=True)
class Command:
    """One host command: what it is for, its bytes, and the test of a reply frame."""

    what: str
    data: bytes
    reply: Reply


@dataclass(frozen=True)
class Plan:
    """How to find and configure one kind of device. ``bauds``: its usual rates, in the order to try;
    ``listen``: how long (s) to listen at one rate for the stream when the ping gets no answer (the
    longest output period of the device, and some); ``configure(rate_hz)``: the commands that set it up;
    ``decoder(baud)``: the host-side decoder, which also yields the device's replies."""

    device: str
    bauds: tuple[int, ...]
    listen: float
    ping: Command
    configure: Callable[[float], list[Command]]
    decoder: Callable[[int], StreamDecoder]
