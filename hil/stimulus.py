"""The bench's device side: schedules played onto a unit's ports while each device answers the unit's
commands, in one process of its own.

Unlike ``hil.replay``, which only sends, a ``Stimulus`` port may have a ``responder`` (an object with
``handle(data, t) -> bytes`` and a ``baud``: a ``firmware_sim`` device model, passed in; this package
does not import it). Host bytes are gathered until the line has been quiet a few byte times, handed to
the responder as one burst, and its answer goes on the line as soon as the write in progress is done (a
UART does not interleave two packets). Answers are given from the moment the ports are open, before the
schedule starts, so that a unit that configures its devices at start-up finds them alive; the schedule
starts at the monotonic time sent by ``Stimulus.go``. A responder's baud change paces the later writes.

What each port sent is recorded: per schedule item its planned and actual first-byte time, and the
host's bytes and the answers with their times (``Played``). The process ignores SIGINT (the terminal's
Ctrl-C reaches the whole process group): it stops at ``stop()`` and answers with what it did, so that a
run stopped by the user still has its record. It ends when its parent dies (``hil.vserial``).
"""

from __future__ import annotations

import heapq
import math
import multiprocessing as mp
import os
import select
import signal
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from drivers import ports
from hil.replay import BusSpec, Workers, _natural_end, open_bus, work_in_child
from hil.vserial import SLICE, SPIN

STOP_POLL = 0.05  # s: longest wait between looks at the stop flag
QUIET_BYTES = 4  # byte times without a host byte that end a command burst
QUIET_MIN = 0.002  # s
# lateness histogram: log-spaced bins from LATE_LOW, LATE_PER_DECADE a decade (12 % wide), over
# LATE_DECADES; bin 0 holds everything earlier than LATE_LOW, the last everything beyond the top
LATE_LOW = 1e-6  # s
LATE_PER_DECADE = 20
LATE_DECADES = 7
LATE_BINS = LATE_PER_DECADE * LATE_DECADES + 2


class StimulusError(Exception):
    """Ports that could not be opened, or a failure while playing."""


@dataclass(frozen=True)
class SerialPort:
    """One device's line: ``target`` a pty master fd or a pyserial URL / path (opened at ``baud``);
    ``schedule`` ``(t, bytes)`` in time order; ``responder`` answers the host's bytes (or None)."""

    name: str
    target: int | str
    schedule: Sequence[tuple[float, bytes]]
    baud: int
    responder: Any = None


@dataclass(frozen=True)
class CanPort:
    """CAN frames ``(t, can.Message)`` in time order onto the bus ``target`` opens. Error frames are sent
    only where ``error_frames`` (an slcan adapter cannot put one on the bus)."""

    name: str
    target: BusSpec
    schedule: Sequence[tuple[float, can.Message]]
    error_frames: bool = True


Port = SerialPort | CanPort


@dataclass
class Played:
    """What one port did: ``index`` of each schedule item sent (``loop`` of it), ``planned`` and
    ``actual`` first-byte times (monotonic s), ``host`` (t, bytes) the unit sent, ``replies`` (t, bytes)
    the responder's answers as they went; ``dropped`` bytes a pty would not take (nobody reading) and
    ``skipped`` items the port cannot carry (error frames on slcan)."""

    index: np.ndarray
    loop: np.ndarray
    planned: np.ndarray
    actual: np.ndarray
    host: list[tuple[float, bytes]] = field(default_factory=list)
    replies: list[tuple[float, bytes]] = field(default_factory=list)
    dropped: int = 0
    skipped: int = 0


class Stimulus:
    """The ports of a run in their own forked process (start it from the main thread before other
    threads). ``go(t0)`` starts the schedules at monotonic ``t0``; ``stop()`` ends early; ``result()``
    waits for what was played. ``progress`` is shared: per port the items sent so far and the worst
    lateness (s) since a reader last set it to 0 (``worst_lateness``), for a status line; so is
    ``histogram``, each port's lateness so far in ``LATE_BINS`` counts (``lateness_quantile``)."""

    def __init__(self, port_list: Sequence[Port], speed: float = 1.0, loops: int = 1,
                 span: float | None = None) -> None:
        if speed <= 0:
            raise ValueError("speed must be positive")
        if loops < 1:
            raise ValueError("loops must be at least 1")
        self.ports = list(port_list)
        busy = [p for p in self.ports if p.schedule]
        self.origin = min((p.schedule[0][0] for p in busy), default=0.0)
        # a loop starts one median interval after the previous one's last item, as a capture would go on
        last = max((_natural_end(p) for p in busy), default=self.origin)
        self.span = (last - self.origin) if span is None else span
        self.speed, self.loops = speed, loops
        ctx = mp.get_context("fork")
        self.progress = ctx.Array("d", 2 * len(self.ports), lock=False)
        self.histogram = ctx.Array("q", LATE_BINS * len(self.ports), lock=False)
        self.t0: float | None = None
        self._workers = Workers(_child, [(self.ports, self.origin, speed, loops, self.span, self.progress,
                                          self.histogram)], "navhil-bench-ports", StimulusError)

    @property
    def end(self) -> float | None:
        """Monotonic s when the last item is due (None before ``go``)."""
        if self.t0 is None:
            return None
        last = max((p.schedule[-1][0] for p in self.ports if p.schedule), default=self.origin)
        return self.t0 + (last - self.origin + self.span * (self.loops - 1)) / self.speed

    def worst_lateness(self, k: int) -> float:
        """Port ``k``'s worst lateness (s) since the last call."""
        late = self.progress[2 * k + 1]
        self.progress[2 * k + 1] = 0.0
        return late

    def lateness_quantile(self, k: int, q: float) -> float | None:
        """Port ``k``'s lateness (s) at quantile ``q`` of every item sent so far, to the top of its bin
        (None before the first)."""
        return late_quantile(self.histogram[k * LATE_BINS:(k + 1) * LATE_BINS], q)

    def go(self, t0: float) -> None:
        self.t0 = t0
        self._workers.send(t0)

    def stop(self) -> None:
        self._workers.stop_event.set()

    @property
    def running(self) -> bool:
        return self._workers.running

    def result(self, timeout: float | None = None) -> dict[str, Played]:
        (played,) = self._workers.results(timeout)
        return played

    def kill(self) -> None:
        self._workers.kill()


# -- the process ------------------------------------------------------------------------------------------
class _Line:
    """A serial port from the device's side."""

    def __init__(self, port: SerialPort, opened: list[Any]) -> None:
        self.port = port
        self.responder = port.responder
        self.serial = None
        if isinstance(port.target, int):
            self.fd = port.target
        else:
            self.serial = ports.open_serial(port.target, port.baud, timeout=0)
            opened.append(self.serial)
            try:
                self.fd = self.serial.fileno()
            except (AttributeError, OSError, ValueError):  # a URL without a file (socket://...): no answers
                self.fd = -1
                self.responder = None
        self.buf = bytearray()
        self.t_first = 0.0
        self.t_last = 0.0
        self.pending = b""  # an answer waiting for the write in progress to end
        self.mid_write = False
        self.dropped = 0

    @property
    def baud(self) -> int:
        return int(getattr(self.responder, "baud", None) or self.port.baud)

    def quiet(self) -> float:
        return max(QUIET_MIN, QUIET_BYTES * 10.0 / self.baud)

    def write(self, data: bytes) -> None:
        if self.serial is not None:
            self.serial.write(data)
            return
        # a full pty (its reader stopped reading) must not block the bench: drop, as a line would
        if not select.select([], [self.fd], [], 0)[1]:
            self.dropped += len(data)
            return
        view = memoryview(data)
        while view:
            try:
                view = view[os.write(self.fd, view):]
            except BlockingIOError:
                self.dropped += len(view)
                return

    def read(self) -> None:
        try:
            data = os.read(self.fd, 4096)
        except (BlockingIOError, OSError):
            return
        if data:
            now = time.monotonic()
            if not self.buf:
                self.t_first = now
            self.buf += data
            self.t_last = now


def late_bin(late: float) -> int:
    """The histogram bin of a lateness (s)."""
    if not late >= LATE_LOW:
        return 0
    return min(LATE_BINS - 1, 1 + int(math.log10(late / LATE_LOW) * LATE_PER_DECADE))


def late_quantile(counts: Sequence[int], q: float) -> float | None:
    """The lateness (s) at quantile ``q`` of a histogram: the top of the bin that holds the
    ``ceil(q * n)``-th smallest (so never below the true figure, and at most one bin above it); the last
    bin has no top and reads as infinity."""
    n = sum(counts)
    if n == 0:
        return None
    rank = max(1, math.ceil(q * n - 1e-9))
    seen = 0
    for k, c in enumerate(counts):
        seen += c
        if seen >= rank:
            return math.inf if k == LATE_BINS - 1 else LATE_LOW * 10 ** (k / LATE_PER_DECADE)
    return math.inf


def _child(port_list: list[Port], origin: float, speed: float, loops: int, span: float, progress: Any,
           histogram: Any, stop: Any, conn: Any) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # stop() ends the run, with its record

    def open_all(opened: list[Any]) -> list[Any]:
        out: list[Any] = []
        for p in port_list:
            if isinstance(p, CanPort):
                bus = open_bus(p.target)
                opened.append(bus)
                out.append(bus)
            else:
                out.append(_Line(p, opened))
        return out

    work_in_child(conn, open_all, lambda ends: _run(port_list, ends, origin, speed, loops, span, progress,
                                                      histogram, stop, conn))


# an event: (due, port number, payload, wire start or None, loop, index, last piece of its item)
Event = tuple[float, int, Any, float | None, int, int, bool]


def _events(k: int, port: Port, line: Any, t0: float, origin: float, speed: float, loops: int,
            span: float) -> Iterator[Event]:
    line_free = -math.inf
    for loop in range(loops):
        for index, (t, item) in enumerate(port.schedule):
            due = t0 + (t - origin + loop * span) / speed
            if isinstance(port, CanPort):
                yield due, k, item, due, loop, index, True
                continue
            if not item:
                continue
            byte_time = 10.0 / line.baud  # the responder may have changed the baud
            per_slice = max(1, int(SLICE / byte_time))
            start = max(due, line_free)
            for j in range(0, len(item), per_slice):
                piece = item[j:j + per_slice]
                yield (start + (j + len(piece)) * byte_time, k, piece, start if j == 0 else None, loop, index,
                       j + per_slice >= len(item))
            line_free = start + len(item) * byte_time


def _run(port_list: list[Port], ends: list[Any], origin: float, speed: float, loops: int, span: float,
         progress: Any, histogram: Any, stop: Any, conn: Any) -> dict[str, Played]:
    lines = {e.fd: e for e in ends if isinstance(e, _Line) and e.responder is not None}
    for fd in lines:
        os.set_blocking(fd, False)
    clock0 = time.monotonic()

    def serve(timeout: float) -> None:
        """Wait up to ``timeout`` s for host bytes; answer the bursts the quiet line has ended."""
        now = time.monotonic()
        for ln in lines.values():
            if ln.buf:
                timeout = min(timeout, max(0.0, ln.t_last + ln.quiet() - now))
        ready = select.select(list(lines), [], [], max(timeout, 0.0))[0] if lines else time.sleep(timeout)
        for fd in ready or ():
            lines[fd].read()
        now = time.monotonic()
        for ln in lines.values():
            if ln.buf and now - ln.t_last >= ln.quiet():
                data = bytes(ln.buf)
                ln.buf.clear()
                host[ln.port.name].append((ln.t_first, data))
                ln.pending += ln.responder.handle(data, ln.t_first - clock0)
            if ln.pending and not ln.mid_write:
                replies[ln.port.name].append((time.monotonic(), ln.pending))
                ln.write(ln.pending)
                ln.pending = b""

    host: dict[str, list[tuple[float, bytes]]] = {p.name: [] for p in port_list}
    replies: dict[str, list[tuple[float, bytes]]] = {p.name: [] for p in port_list}
    record: list[tuple[list[int], list[int], list[float], list[float]]] = [
        ([], [], [], []) for _ in port_list]
    skipped = [0] * len(port_list)
    # answer commands until told when to start (or to stop)
    t0 = None
    while t0 is None:
        if stop.is_set():
            return _played(port_list, ends, record, host, replies, skipped)
        if conn.poll(0):
            t0 = conn.recv()
            break
        serve(min(STOP_POLL, 0.01))
    events = heapq.merge(*(_events(k, p, ends[k], t0, origin, speed, loops, span)
                           for k, p in enumerate(port_list)), key=lambda e: e[0])
    for due, k, payload, wire_start, loop, index, last in events:
        while True:
            left = due - time.monotonic()
            if left <= 0 or stop.is_set():
                break
            if left > SPIN:
                serve(min(left - SPIN, STOP_POLL))
        if stop.is_set():
            break
        end = ends[k]
        if wire_start is not None:
            late = time.monotonic() - due
            rec = record[k]
            rec[0].append(index)
            rec[1].append(loop)
            rec[2].append(wire_start)
            # never before the port's previous item: a late port writes items back to back, and a first
            # piece shorter than the one before would otherwise date its item earlier
            rec[3].append(max(wire_start + late, rec[3][-1] if rec[3] else -math.inf))
            progress[2 * k] += 1
            progress[2 * k + 1] = max(progress[2 * k + 1], late)  # the status line takes and resets it
            histogram[k * LATE_BINS + late_bin(late)] += 1
        if isinstance(end, _Line):
            end.mid_write = not last
            end.write(payload)
            if last and end.pending:
                replies[end.port.name].append((time.monotonic(), end.pending))
                end.write(end.pending)
                end.pending = b""
        else:
            port = port_list[k]
            if payload.is_error_frame and not (isinstance(port, CanPort) and port.error_frames):
                skipped[k] += 1
                continue
            try:
                end.send(payload)
            except can.CanError:
                skipped[k] += 1
            _drain(end)
    # answer what is still being said, briefly: the last command of a unit gets its reply
    t_end = time.monotonic() + 0.05
    while time.monotonic() < t_end and not stop.is_set():
        serve(0.01)
    return _played(port_list, ends, record, host, replies, skipped)


def _drain(bus: Any) -> None:
    """Throw away what an slcan adapter said back (its transmit acknowledgements): python-can reads them
    only in ``recv``, which the bench never calls on a bus it plays onto, and an adapter that finds its
    host not reading stops taking frames (the kernel holds about 20 KB of them for a pty: under 10 s of
    a babbling node's). Other frames on the bus are not the bench's to record."""
    port = getattr(bus, "serialPortOrig", None)  # python-can's slcan bus: its serial port
    if port is None:
        return
    try:
        if port.in_waiting:
            port.reset_input_buffer()
    except (OSError, ValueError):
        pass


def _played(port_list: list[Port], ends: list[Any], record: list, host: dict, replies: dict,
            skipped: list[int]) -> dict[str, Played]:
    out = {}
    for k, p in enumerate(port_list):
        r = record[k]
        end = ends[k]
        out[p.name] = Played(np.array(r[0], dtype=np.int64), np.array(r[1], dtype=np.int64), np.array(r[2]),
                             np.array(r[3]), host[p.name], replies[p.name],
                             end.dropped if isinstance(end, _Line) else 0, skipped[k])
    return out
