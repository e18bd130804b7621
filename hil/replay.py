"""Replay recorded schedules onto serial ports and CAN buses with their original timing.

A schedule is what a capture's raw channel holds: ``(t, bytes)`` per device (``t`` = arrival time of the
first byte, s, any clock) or ``(t, can.Message)`` for a CAN bus. Every item is due at
``t0 + (t - origin + loop * span) / speed`` on the monotonic clock, an absolute schedule, so lateness
never accumulates. Serial bytes are paced at each port's line rate (``hil.vserial.line_slices``): ptys
deliver at once whatever baud is set, a UART does not.

Replay runs in a process of its own (forked): an interpreter holding the replayer and a reader shares one
GIL between them (docs/architecture.md#threads-and-processes). By default one process holds every port of a
run; a process per port (``per_port=True``) spins a core per port, and ``benchmarks/replay_timing.py``
compares the two. On a machine busy with other work, real-time priority (``realtime=``) for the replayer
and, one step above it, the reader is what keeps the lateness down (the same benchmark, with and without).

``Workers`` (forked processes that open their ports, say so, work and answer over a pipe) also runs the
receiver of ``hil.timing``. A worker ends when the process that started it dies, even by SIGKILL, and at
a SIGTERM, SIGINT or SIGHUP of its own (``hil.vserial.bind_to_parent``).
"""

from __future__ import annotations

import collections
import heapq
import itertools
import math
import multiprocessing as mp
import multiprocessing.connection as mpc
import os
import select
import statistics
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np
from can.interfaces.slcan import slcanBus

from drivers import ports
from hil.vserial import SPIN, bind_to_parent, line_slices, parent_death_signal

BusSpec = str | Mapping[str, Any]  # a drivers.ports.open_can spec, or keyword arguments of can.Bus
STOP_POLL = 0.05  # s: longest sleep between looks at the stop flag
OPEN_TIMEOUT = 10.0  # s: opening ports and buses in the replay process
# At SCHED_FIFO a sleep wakes far closer to its time than without (docs/architecture.md#real-time-budget),
# and a spinning real-time process keeps a reader of the same priority off its core: spin only the last
# 0.1 ms.
RT_SPIN = 0.0001


class ReplayError(Exception):
    """A replay that could not open its ports or failed while sending."""


@dataclass(frozen=True)
class SerialTrack:
    """One device's bytes: ``target`` is a pty master fd (``PtyPair.master``) or a pyserial URL / device
    path the replayer opens at ``baud``; ``schedule`` is ``(t, bytes)`` in time order."""

    name: str
    target: int | str
    schedule: Sequence[tuple[float, bytes]]
    baud: int


@dataclass(frozen=True)
class CanTrack:
    """CAN frames ``(t, can.Message)`` in time order, sent onto the bus ``target`` opens."""

    name: str
    target: BusSpec
    schedule: Sequence[tuple[float, can.Message]]


Track = SerialTrack | CanTrack


@dataclass(frozen=True)
class Sent:
    """What one track sent, in send order: schedule ``index`` and ``loop`` of each item, when it was due on
    the line (``planned``: its scheduled time, or later while the line was still busy) and when it went
    (``actual``: planned plus the lateness of its first write). Times monotonic s. ``dropped``: bytes a
    pty did not take because nobody read its other end (a line does not wait for its reader either)."""

    index: np.ndarray
    loop: np.ndarray
    planned: np.ndarray
    actual: np.ndarray
    dropped: int = 0


@dataclass(frozen=True)
class ReplayResult:
    t0: float  # monotonic s at which schedule time ``origin`` was replayed
    origin: float  # the earliest schedule time of the run
    speed: float
    span: float  # schedule seconds between loops
    stopped: bool  # stop() ended the run before the schedule did
    tracks: dict[str, Sent]
    items: dict[str, Sequence[Any]]  # the schedules' payloads (bytes or can.Message), by index

    def schedule(self, name: str, actual: bool = False) -> list[tuple[float, Any]]:
        """What ``name`` sent as ``(monotonic s, payload)``: planned times, or actual ones; the schedule
        a receiver's record is compared with (``hil.timing.compare``)."""
        s = self.tracks[name]
        times = s.actual if actual else s.planned
        items = self.items[name]
        return [(float(t), items[i]) for t, i in zip(times, s.index, strict=True)]


class Workers:
    """Forked processes that each open their ports, say so, work until done or stopped and answer with
    what they did (``work_in_child`` on the child side); ``stop_event`` is shared by all. Forked: start
    them from the main thread before it starts threads of its own (a fork copies locks other threads may
    hold, and a worker is told when the thread that forked it ends)."""

    def __init__(self, target: Callable[..., None], args: Sequence[tuple], name: str,
                 error: type[Exception], realtime: int | None = None) -> None:
        ctx = mp.get_context("fork")
        self.stop_event = ctx.Event()
        self._error = error
        self._procs: list[mp.process.BaseProcess] = []
        self._conns: list[mpc.Connection] = []
        for a in args:
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(parent_death_signal(), realtime, target, *a,
                                                     self.stop_event, child), daemon=True, name=name)
            proc.start()
            child.close()
            self._procs.append(proc)
            self._conns.append(parent)
        try:
            for conn in self._conns:
                if not conn.poll(OPEN_TIMEOUT):
                    raise error(f"{name} did not open its ports in {OPEN_TIMEOUT:g} s")
                self._answer(conn)
        except BaseException:
            self.kill()
            raise

    def send(self, obj: Any) -> None:
        for conn in self._conns:
            conn.send(obj)

    @property
    def running(self) -> bool:
        return any(p.is_alive() for p in self._procs)

    def results(self, timeout: float | None = None) -> list[Any]:
        """Each process's answer, once all have ended (``timeout`` s, then TimeoutError)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        out = []
        for conn in self._conns:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not conn.poll(left):
                raise TimeoutError(f"still running after {timeout} s")
            out.append(self._answer(conn))
        for p in self._procs:
            p.join(5.0)
        return out

    def close(self, wait: Callable[[float], Any], interrupted: bool = False) -> None:
        """Stop, collect with ``wait`` (given a timeout), and kill what did not end. ``interrupted``: an
        exception (Ctrl-C, SIGTERM) is already on its way out; workers that the same signal ended
        without an answer are then no error of their own."""
        self.stop_event.set()
        try:
            wait(10.0)
        except Exception:
            if not interrupted:
                raise
        finally:
            self.kill()

    def kill(self) -> None:
        self.stop_event.set()
        for p in self._procs:
            if p.is_alive():
                p.kill()

    def _answer(self, conn: mpc.Connection) -> Any:
        try:
            kind, payload = conn.recv()
        except EOFError:
            raise self._error("worker process ended without a word") from None
        if kind == "error":
            raise self._error(payload)
        return payload


def _worker(arm: Callable[[], None], realtime: int | None, target: Callable[..., None], *args: Any) -> None:
    bind_to_parent(arm)
    if realtime is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime))
        except OSError as e:
            args[-1].send(("error", f"cannot take real-time priority {realtime} (SCHED_FIFO): {e.strerror}"))
            return
    target(*args)


def work_in_child(conn: mpc.Connection, open_ports: Callable[[list[Any]], Any],
                  work: Callable[[Any], Any]) -> None:
    """The child side of ``Workers``: ``open_ports(opened)`` (appending what it opens to ``opened``, closed
    on the way out), "ready", then ``work(what open_ports returned)`` and its answer, or the error."""
    opened: list[Any] = []
    try:
        ready = open_ports(opened)
        conn.send(("ready", None))
        conn.send(("done", work(ready)))
    except Exception as e:
        conn.send(("error", f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=3)}"))
    finally:
        for port in opened:
            (port.shutdown if isinstance(port, can.BusABC) else port.close)()


def open_bus(spec: BusSpec) -> can.BusABC:
    """A python-can bus from a ``drivers.ports.open_can`` spec or ``can.Bus`` keyword arguments. An slcan
    adapter is asked its version first: python-can does not wait for the answer to its open command, so
    a frame sent at once could meet a channel the adapter has not opened yet."""
    bus = ports.open_can(spec) if isinstance(spec, str) else can.Bus(**spec)
    if isinstance(bus, slcanBus) and bus.get_version(OPEN_TIMEOUT) == (None, None):
        bus.shutdown()
        raise ReplayError(f"the slcan adapter at {bus.channel_info} does not answer")
    return bus


class Replay:
    """A running replay: ``wait()`` for its result, ``stop()`` to end it early. Use as a context manager
    to stop and collect it on the way out."""

    def __init__(self, workers: Workers, tracks: Sequence[Track], t0: float, origin: float, speed: float,
                 span: float, end: float | None) -> None:
        self._workers = workers
        self._tracks = tracks
        self.t0, self.origin, self.speed, self.span = t0, origin, speed, span
        self.end = end  # monotonic s when the last item is off the line; None when looping forever
        self._result: ReplayResult | None = None

    def stop(self) -> None:
        """Ask the replay to end after the write in progress."""
        self._workers.stop_event.set()

    @property
    def running(self) -> bool:
        return self._workers.running

    def wait(self, timeout: float | None = None) -> ReplayResult:
        """Block until the replay ends (``timeout`` s, then TimeoutError); return what was sent."""
        if self._result is None:
            tracks: dict[str, Sent] = {}
            stopped = False
            for sent, was_stopped in self._workers.results(timeout):
                tracks.update(sent)
                stopped |= was_stopped
            items = {tr.name: [item for _, item in tr.schedule] for tr in self._tracks}
            self._result = ReplayResult(self.t0, self.origin, self.speed, self.span, stopped, tracks, items)
        return self._result

    def __enter__(self) -> Replay:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self._workers.close(self.wait, interrupted=exc_type is not None)


def start(tracks: Sequence[Track], speed: float = 1.0, loops: int | None = 1, span: float | None = None,
          t0: float | None = None, lead: float = 0.2, per_port: bool = False,
          realtime: int | None = None) -> Replay:
    """Start replaying ``tracks``; returns once the ports are open and the start time is fixed.

    ``speed`` divides schedule intervals (line time per byte stays that of the baud); ``loops`` repeats
    the run (None: until ``stop()``), each repetition shifted by ``span`` schedule seconds (default: the
    longest track's last time plus its median interval, from the run's earliest time). ``t0`` is the
    monotonic time to start at (default: ``lead`` s after the ports are open). ``per_port`` gives each
    track a process of its own. ``realtime`` runs the replay processes at that SCHED_FIFO priority (1-99;
    needs CAP_SYS_NICE): on a machine busy with other work this is what keeps the schedule.
    """
    if speed <= 0:
        raise ValueError("speed must be positive")
    if loops is not None and loops < 1:
        raise ValueError("loops must be at least 1 (None: forever)")
    if len({tr.name for tr in tracks}) != len(tracks):
        raise ValueError("track names must differ")
    busy = [tr for tr in tracks if tr.schedule]
    origin = min((tr.schedule[0][0] for tr in busy), default=0.0)
    if span is None:
        span = max((_natural_end(tr) - origin for tr in busy), default=0.0)
    if span <= 0 and loops != 1:
        raise ValueError("looping needs a positive span")
    groups = [[tr] for tr in tracks] if per_port else [list(tracks)]
    spin = SPIN if realtime is None else RT_SPIN
    workers = Workers(_child, [(g, origin, speed, loops, span, spin) for g in groups], "navhil-replay",
                      ReplayError, realtime)
    t0 = time.monotonic() + lead if t0 is None else t0
    workers.send(t0)
    last = max((_last_off(tr, origin, loops, span) for tr in busy), default=0.0) if loops else 0.0
    end = None if loops is None else t0 + last / speed + max(map(_line_time, tracks), default=0.0)
    return Replay(workers, tracks, t0, origin, speed, span, end)


def replay(tracks: Sequence[Track], **kwargs: Any) -> ReplayResult:
    """``start(tracks, **kwargs).wait()``."""
    return start(tracks, **kwargs).wait()


def line_load(track: SerialTrack, speed: float = 1.0) -> float:
    """The share of its line's capacity ``track`` needs at ``speed`` (10 bits a byte at its baud): above 1
    the line falls behind the schedule, as a real one would."""
    if not track.schedule:
        return 0.0
    seconds = (_natural_end(track) - track.schedule[0][0]) / speed
    bits = 10 * sum(len(data) for _, data in track.schedule)
    return bits / track.baud / seconds if seconds > 0 else math.inf


def can_schedule(source: str | Path | Iterable[can.Message]) -> list[tuple[float, can.Message]]:
    """A CAN track's schedule from a log python-can reads (``.log`` candump, ``.asc``, ``.blf``, ... by
    suffix, ``can.LogReader``) or from messages; times are the messages' timestamps (s)."""
    if isinstance(source, str | Path):
        with can.LogReader(source) as reader:
            return [(m.timestamp, m) for m in reader]
    return [(m.timestamp, m) for m in source]


def _natural_end(tr: Track) -> float:
    times = [t for t, _ in tr.schedule]
    step = statistics.median(np.diff(times)) if len(times) > 1 else 0.0
    return times[-1] + step


def _last_off(tr: Track, origin: float, loops: int, span: float) -> float:
    return tr.schedule[-1][0] - origin + (loops - 1) * span


def _line_time(tr: Track) -> float:
    if isinstance(tr, SerialTrack) and tr.schedule:
        return max(len(b) for _, b in tr.schedule) * 10.0 / tr.baud
    return 0.0


# -- the replay process ------------------------------------------------------------------------------------
# An event: (due, track number, payload, wire start or None, loop, index); payload is bytes or a Message.
Event = tuple[float, int, Any, float | None, int, int]


def _child(tracks: list[Track], origin: float, speed: float, loops: int | None, span: float, spin: float,
           stop: Any, conn: mpc.Connection) -> None:
    work_in_child(conn, lambda opened: [_open(tr, opened) for tr in tracks],
                  lambda sends: _send_all(tracks, sends, conn.recv(), origin, speed, loops, span, spin, stop))


def _open(tr: Track, opened: list[Any]) -> Callable[[Any], int]:
    """The track's writer: sends one payload, returns the bytes the port would not take."""
    if isinstance(tr, CanTrack):
        bus = open_bus(tr.target)
        opened.append(bus)

        def send_can(msg: can.Message) -> int:
            bus.send(msg)
            return 0
        return send_can
    if isinstance(tr.target, int):
        fd = tr.target

        def write_fd(data: bytes) -> int:
            # a full pty (its reader stopped reading) would block the whole replay: drop, as a line would
            if not select.select([], [fd], [], 0)[1]:
                return len(data)
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            return 0
        return write_fd
    port = ports.open_serial(tr.target, tr.baud)
    opened.append(port)

    def write_port(data: bytes) -> int:
        port.write(data)
        return 0
    return write_port


def _send_all(tracks: list[Track], sends: list[Callable[[Any], int]], t0: float, origin: float, speed: float,
              loops: int | None, span: float, spin: float, stop: Any) -> tuple[dict[str, Sent], bool]:
    record: list[tuple[list[int], list[int], list[float], list[float]]] = [([], [], [], []) for _ in tracks]
    events = heapq.merge(*(_events(k, tr, t0, origin, speed, loops, span) for k, tr in enumerate(tracks)),
                         key=lambda e: e[0])
    dropped = [0] * len(tracks)
    stopped = False
    for due, k, payload, wire_start, loop, index in events:
        if not _wait(due, spin, stop):
            stopped = True
            break
        if wire_start is not None:
            late = time.monotonic() - due
            rec = record[k]
            rec[0].append(index)
            rec[1].append(loop)
            rec[2].append(wire_start)
            rec[3].append(wire_start + late)
        dropped[k] += sends[k](payload)
    sent = {tr.name: Sent(np.array(r[0], dtype=np.int64), np.array(r[1], dtype=np.int64), np.array(r[2]),
                          np.array(r[3]), n) for tr, r, n in zip(tracks, record, dropped, strict=True)}
    return sent, stopped


def _events(k: int, tr: Track, t0: float, origin: float, speed: float, loops: int | None,
            span: float) -> Iterator[Event]:
    placed: collections.deque[tuple[int, int]] = collections.deque()

    def due_items() -> Iterator[tuple[float, Any]]:
        for loop in range(loops) if loops is not None else itertools.count():
            for index, (t, item) in enumerate(tr.schedule):
                if isinstance(tr, SerialTrack) and not item:
                    continue  # nothing goes on the line
                placed.append((loop, index))
                yield t0 + (t - origin + loop * span) / speed, item

    if isinstance(tr, CanTrack):
        for due, msg in due_items():
            loop, index = placed.popleft()
            yield due, k, msg, due, loop, index
        return
    for due, piece, wire_start in line_slices(due_items(), tr.baud):
        if wire_start is not None:
            loop, index = placed.popleft()
        yield due, k, piece, wire_start, loop, index


def _wait(deadline: float, spin: float, stop: Any) -> bool:
    """Sleep, then spin the last ``spin`` s, until ``deadline`` (monotonic s); False when stop was asked
    for first."""
    if stop.is_set():
        return False
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return True
        if left > spin:
            time.sleep(min(left - spin, STOP_POLL))
            if stop.is_set():
                return False
