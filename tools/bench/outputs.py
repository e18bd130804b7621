"""The unit's outputs as the bench reads them: ``SerialOut``, a serial port it writes (a pty at
``DIR/out-NAME`` with ``--ports-dir``, or a real port), and ``OutCan``, its CAN output end with
``--ports-dir``: the bench itself plays the slcan adapter the unit writes to at ``DIR/out-can``, and
reads its frames off the pty in whole reads.

The unit's bytes are taken by ``hil.canlink.take``, the hub's own step: its adapter commands answered
as the hub answers them (open, bit rate, version, status, ...), over-long garbage dropped with BEL. Each
frame line is stamped with the time its last bit would leave a bus of the unit's bit rate (frames one after
the other, as ``hil.canlink.SlcanHub`` delivers them), from the moment the read returned it. An answer the
unit does not read is dropped, as an adapter whose buffer is full drops it: python-can's ``slcan`` bus reads
its port only in ``recv``, so a unit that only sends never reads the transmit acknowledgements
(``z``/``Z``), and an adapter end that waited for room for them would stop taking the unit's frames once
about 20 KB of them had piled up (under a minute of a 100 Hz ARI + ACCS output), and the unit's next send
would wait for ever.

Reading the pty here, instead of through a second slcan end of a hub and python-can (which reads a byte
a call and polls every millisecond), also leaves more of the machine to the unit and the ports.
"""

from __future__ import annotations

import os
import select
import threading
import time

import can

from hil import canlink
from hil.vserial import PtyPair

POLL = 0.05  # s: longest wait between looks at the halt flag


def message(line: bytes, t: float) -> can.Message:
    """A frame line (``hil.canlink.reply`` checked it) as a ``can.Message`` stamped ``t``."""
    kind = line[:1]
    extended = kind in b"TRDB"
    n = 8 if extended else 3
    ident = int(line[1:1 + n], 16)
    code = int(line[1 + n:2 + n], 16)
    fd = kind in b"dDbB"
    remote = kind in b"rR"
    length = can.util.dlc2len(code) if fd else code
    data = b"" if remote else bytes.fromhex(line[2 + n:2 + n + 2 * length].decode())
    return can.Message(timestamp=t, arbitration_id=ident, is_extended_id=extended, is_remote_frame=remote,
                       is_fd=fd, bitrate_switch=kind in b"bB", dlc=length, data=data)


class OutCan(threading.Thread):
    """A pty the unit opens at ``path`` as an slcan adapter; ``got`` is what it sent, ``(monotonic s,
    can.Message)``; ``is_open()`` whether it has opened its channel."""

    def __init__(self) -> None:
        super().__init__(daemon=True, name="navhil-bench-out")
        self.pty = PtyPair()
        self.path = self.pty.path
        os.set_blocking(self.pty.master, False)
        self.channel = canlink._Channel(self.pty.master)
        self.got: list[tuple[float, can.Message]] = []
        self.dropped_answers = 0
        self.halt = threading.Event()
        self.error = ""

    def is_open(self) -> bool:
        return self.channel.mode != "closed"

    def _answer(self, channel: canlink._Channel, data: bytes) -> None:
        try:
            if canlink.answer(channel, data):
                return
        except BlockingIOError:  # the master is non-blocking: room for part of it only
            pass
        self.dropped_answers += 1

    def run(self) -> None:
        fd = self.pty.master
        bus_free = 0.0
        while not self.halt.is_set():
            if not select.select([fd], [], [], POLL)[0]:
                continue
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                continue
            except OSError as e:  # the bench holds the slave open, so this is not the unit closing it
                self.error = e.strerror or type(e).__name__
                return
            frames, bus_free = canlink.take(self.channel, data, bus_free, time.monotonic(), self._answer)
            self.got += [(t, message(frame, t)) for t, frame in frames]

    def close(self) -> None:
        self.halt.set()
        if self.is_alive():
            self.join(2.0)
        self.pty.close()


class SerialOut(threading.Thread):
    """A serial port the unit writes: a pty it opens at ``path`` (``target`` None), or a device path /
    pyserial URL opened at ``baud``; ``got`` is every read, ``(monotonic s when it returned, bytes)``."""

    def __init__(self, baud: int, target: str | None = None) -> None:
        super().__init__(daemon=True, name="navhil-bench-out-serial")
        self.pty = PtyPair() if target is None else None
        self.serial = None
        if self.pty is not None:
            self.path = self.pty.path
            self.fd = self.pty.master
        else:
            from drivers import ports

            assert target is not None
            self.serial = ports.open_serial(target, baud, timeout=POLL)
            self.path = target
            self.fd = -1
        self.got: list[tuple[float, bytes]] = []
        self.halt = threading.Event()
        self.error = ""

    def run(self) -> None:
        while not self.halt.is_set():
            try:
                if self.serial is not None:
                    data = self.serial.read(max(1, self.serial.in_waiting))
                elif select.select([self.fd], [], [], POLL)[0]:
                    data = os.read(self.fd, 65536)
                else:
                    continue
            except (OSError, ValueError) as e:  # the serial port went away
                self.error = str(e) or type(e).__name__
                return
            if data:
                self.got.append((time.monotonic(), data))

    def close(self) -> None:
        self.halt.set()
        if self.is_alive():
            self.join(2.0)
        if self.pty is not None:
            self.pty.close()
        if self.serial is not None:
            self.serial.close()
