"""The simulated devices live on ports, in real time: each streams at its configuration and answers the
commands that arrive on its port, in a process of its own so that its timing holds (one interpreter
running writer and reader showed 10 ms stalls, docs/architecture.md#threads-and-processes).

A port is a pty master fd (``hil.vserial.PtyPair.master``; the logger opens ``PtyPair.path``) or any
pyserial URL / device path (a USB adapter wired to the logger, ``socket://``...). Simulation time
``t`` runs as ``(time.monotonic() - t0) * speed``. Bytes go on the line paced at the device's baud
(``hil.vserial.line_slices``: a pty delivers at once, a UART does not), so at ``speed`` s a stream takes
s times its share of the line (the IMU-440's S1 at 100 Hz, 27 % at 115200 baud, fits up to about 3.5x).

Host bytes are gathered until the line has been quiet for ``QUIET_BYTES`` byte times, then handed to the
device as one burst (``SimDevice.handle``); the reply goes out at once, at the baud in force before the
command (a baud change takes effect after its reply). A device never blocks on its host: when nobody
reads a pty and its buffer is full, the bytes are lost, as on a wire with no listener.

A device's process ends with the process that started it, even one killed by SIGKILL, and at a SIGTERM,
SIGINT or SIGHUP of its own (``hil.vserial.bind_to_parent``).
"""

from __future__ import annotations

import collections
import multiprocessing as mp
import os
import select
import time
from collections.abc import Callable, Mapping
from typing import Any

import serial

from drivers import ports
from firmware_sim.devices import SimDevice
from hil.vserial import SPIN, bind_to_parent, line_slices, parent_death_signal, wait_until

LOOKAHEAD = 0.005  # s of wall time: output computed this far ahead, so each write is on time
POLL = 0.02  # s: the longest wait for host bytes between looks at the stop flag
QUIET_BYTES = 4  # byte times without a byte that end a host burst
QUIET_MIN = 0.002  # s: and never less than this (a pty hands over a write at once)
Target = int | str


class _Line:
    """One port from the device's side: a pty master fd or a pyserial port, paced writes."""

    def __init__(self, target: Target, baud: int) -> None:
        self.baud = baud
        self.port: serial.SerialBase | None = None
        if isinstance(target, int):
            self.fd = target
            os.set_blocking(self.fd, False)
        else:
            self.port = ports.open_serial(target, baud, timeout=0)
            self.fd = -1
        self._line_free = 0.0
        self.lost = 0  # bytes nobody could take

    def set_baud(self, baud: int) -> None:
        if baud == self.baud:
            return  # pyserial reconfigures the port on every assignment
        self.baud = baud
        if self.port is not None:
            self.port.baudrate = baud

    def send(self, at: float, data: bytes) -> None:
        """Put ``data`` on the line from monotonic time ``at`` (or when the line is free)."""
        start = max(at, self._line_free)
        for due, piece, _ in line_slices([(start, data)], self.baud):
            wait_until(due)
            self._write(piece)
        self._line_free = start + len(data) * 10.0 / self.baud

    def _write(self, piece: bytes) -> None:
        if self.port is not None:
            self.port.write(piece)
            return
        try:
            n = os.write(self.fd, piece)
        except BlockingIOError:
            n = 0
        except OSError:  # the other side of the pty has gone: nothing to talk to
            n = 0
        self.lost += len(piece) - n

    def wait_read(self, timeout: float) -> bytes:
        """The bytes that arrive within ``timeout`` s (empty if none), read on until the line is quiet."""
        data = self._read(max(timeout, 0.0))
        if not data:
            return b""
        quiet = max(QUIET_MIN, QUIET_BYTES * 10.0 / self.baud)
        while more := self._read(quiet):
            data += more
        return data

    def _read(self, timeout: float) -> bytes:
        if self.port is not None:
            self.port.timeout = timeout
            first = self.port.read(1)
            return first + self.port.read(self.port.in_waiting) if first else b""
        ready, _, _ = select.select([self.fd], [], [], timeout)
        if not ready:
            return b""
        try:
            return os.read(self.fd, 4096)
        except (BlockingIOError, OSError):
            return b""

    def close(self) -> None:
        if self.port is not None:
            self.port.close()


def serve(device: SimDevice, target: Target, t0: float, speed: float = 1.0, until: float | None = None,
          stop: Any = None) -> None:
    """Run ``device`` on ``target`` in this process from monotonic time ``t0`` until simulation time
    ``until`` (s; None: forever) or until ``stop`` (an Event) is set."""
    line = _Line(target, device.baud)
    pending: collections.deque[tuple[float, bytes]] = collections.deque()
    done = 0.0  # simulation time up to which the output has been taken from the device
    try:
        wait_until(t0)
        while not (stop is not None and stop.is_set()):
            now = time.monotonic()
            t_sim = (now - t0) * speed
            if until is not None and t_sim >= until:
                break
            horizon = t_sim + LOOKAHEAD * speed
            pending.extend(device.output(done, horizon))
            done = horizon
            while pending and t0 + pending[0][0] / speed <= time.monotonic() + SPIN:
                t, data = pending.popleft()
                line.set_baud(device.baud)
                line.send(t0 + t / speed, data)
            next_due = t0 + pending[0][0] / speed if pending else time.monotonic() + LOOKAHEAD
            data = line.wait_read(min(next_due - time.monotonic() - SPIN, POLL))
            if data:
                t_rx = (time.monotonic() - t0) * speed
                baud = device.baud
                reply = device.handle(data, t_rx)
                if reply:
                    device.line_busy(t_rx, reply)
                    line.set_baud(baud)
                    line.send(time.monotonic(), reply)
    finally:
        line.close()


def _serve_child(arm: Callable[[], None], *args: Any) -> None:
    bind_to_parent(arm)
    serve(*args)


class LiveRig:
    """Simulated devices running in their own processes; ``stop()`` ends them. A context manager."""

    def __init__(self, procs: dict[str, mp.process.BaseProcess], stop: Any, t0: float, speed: float) -> None:
        self.procs = procs
        self._stop = stop
        self.t0 = t0  # monotonic s at simulation time 0
        self.speed = speed

    def sim_time(self) -> float:
        """The simulation clock now (s)."""
        return (time.monotonic() - self.t0) * self.speed

    @property
    def running(self) -> bool:
        return any(p.is_alive() for p in self.procs.values())

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        for p in self.procs.values():
            p.join(timeout)
            if p.is_alive():
                p.kill()
                p.join(timeout)

    def __enter__(self) -> LiveRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start(devices: Mapping[str, SimDevice], targets: Mapping[str, Target], speed: float = 1.0,
          t0: float | None = None, until: float | None = None, lead: float = 0.1) -> LiveRig:
    """Start each device (name -> device) on its port (name -> pty master fd or URL) in its own forked
    process, which ends when this one does; simulation time 0 is at monotonic ``t0`` (default ``lead`` s
    from now). Call it from the main thread (a child is told when the thread that forked it ends)."""
    if speed <= 0:
        raise ValueError("speed must be positive")
    missing = set(devices) - set(targets)
    if missing:
        raise ValueError(f"no port for {', '.join(sorted(missing))}")
    ctx = mp.get_context("fork")
    stop = ctx.Event()
    t0 = time.monotonic() + lead if t0 is None else t0
    procs = {}
    for name, dev in devices.items():
        args = (parent_death_signal(), dev, targets[name], t0, speed, until, stop)
        p = ctx.Process(target=_serve_child, args=args, daemon=True, name=f"navhil-sim-{name}")
        p.start()
        procs[name] = p
    return LiveRig(procs, stop, t0, speed)
