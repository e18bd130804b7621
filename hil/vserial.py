"""Virtual serial lines: pty pairs in raw mode, and a writer that paces bytes as a real line would.

A pty delivers bytes as fast as they are written, whatever baud is set, so the writer spreads each
chunk over its line time (10 bits a byte at 8N1) in slices of a few bytes, on an absolute
schedule so that errors do not accumulate. It runs in its own process: one interpreter holding both
the writer and the reader showed 10 ms stalls (docs/architecture.md#threads-and-processes).

A process forked to play a device or a line (here, ``firmware_sim.live``, ``hil.replay``) calls
``bind_to_parent`` first: it ends when its parent dies, even by SIGKILL, and at SIGTERM, SIGINT or SIGHUP,
instead of running on with its ports held open.
"""

from __future__ import annotations

import ctypes
import math
import multiprocessing as mp
import os
import signal
import sys
import time
import tty
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

SPIN = 0.0015  # sleep until this close to a deadline, then spin: removes most wake-up lateness
SLICE = 0.0003  # line time per write slice (s): a pty hands a slice over at once, a UART byte by byte

Slice = tuple[float, bytes, float | None]  # (write at, bytes, wire start of the chunk on its first slice)
PR_SET_PDEATHSIG = 1  # linux/prctl.h
CHILD_STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)


@dataclass
class PtyPair:
    """A raw pty pair: the device side writes ``master``, the application opens ``path``."""

    master: int = field(init=False)
    slave: int = field(init=False)
    path: str = field(init=False)

    def __post_init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> PtyPair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def parent_death_signal(sig: int = signal.SIGTERM) -> Callable[[], None]:
    """A function that, called in a child process, has the kernel send it ``sig`` when its parent dies
    (Linux ``prctl(PR_SET_PDEATHSIG)``; elsewhere it does nothing), and ends the child at once when the
    parent died before that. Made in the parent, so that the child only makes a system call: usable as
    ``subprocess.Popen(preexec_fn=...)`` (the setting survives the exec). The signal comes when the
    parent *thread* that started the child ends: start children from the main thread."""
    parent = os.getpid()
    prctl = None
    if sys.platform.startswith("linux"):
        try:
            prctl = ctypes.CDLL(None, use_errno=True).prctl
            prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
        except (OSError, AttributeError):
            prctl = None

    def arm() -> None:
        if prctl is not None:
            prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:  # the parent died before the prctl: nobody would send the signal
            os._exit(0)
    return arm


def _end_child(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


def bind_to_parent(arm: Callable[[], None]) -> None:
    """In a forked child, first thing: end at SIGTERM, SIGINT or SIGHUP (SystemExit, so ``finally``
    blocks close the ports; the handlers a child inherits would only act on the parent's copies of its
    state) and get SIGTERM when the parent dies (``arm``, made by ``parent_death_signal`` before the
    fork)."""
    for sig in CHILD_STOP_SIGNALS:
        signal.signal(sig, _end_child)
    arm()


def open_paths(pid: int) -> set[str]:
    """The files process ``pid`` holds open (Linux /proc). A reader must hold a pty before anything is
    written to it: pyserial empties a port's input when it opens it. Empty once the process has gone."""
    held = set()
    try:
        fds = list(Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return held
    for fd in fds:
        try:
            held.add(os.readlink(fd))
        except OSError:  # closed while we looked
            continue
    return held


def wait_until(deadline: float) -> None:
    """Sleep, then spin, until ``time.monotonic()`` reaches ``deadline``."""
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return
        if left > SPIN:
            time.sleep(left - SPIN)


def line_slices(chunks: Iterable[tuple[float, bytes]], baud: int) -> Iterator[Slice]:
    """Split ``(start, bytes)`` chunks into the writes that reproduce a UART at ``baud`` (8N1).

    Yields ``(due, slice, wire_start)``: write ``slice`` at ``due`` (same clock as the chunk times, s), the
    time its last byte would have left a real line, so a reader stamping "read time minus line time" sees
    the chunk's first byte when the wire would have carried it. ``wire_start`` is when the chunk's first
    byte goes on the line (on its first slice; None on the others): the chunk's own time, or later when
    the previous chunk is still on the line, as on a wire.
    """
    byte_time = 10.0 / baud
    per_slice = max(1, int(SLICE / byte_time))
    line_free = -math.inf
    for t, data in chunks:
        start = max(t, line_free)
        for k in range(0, len(data), per_slice):
            piece = data[k:k + per_slice]
            yield start + (k + len(piece)) * byte_time, piece, start if k == 0 else None
        line_free = start + len(data) * byte_time


def write_paced(fd: int, times: Sequence[float], chunks: Sequence[bytes], baud: int, t0: float,
                speed: float = 1.0) -> list[float]:
    """Write ``chunks[k]`` starting at ``t0 + times[k] / speed`` (monotonic s), each spread over its
    line time at ``baud``. A chunk still on the line when the next is due delays it, as on a wire.
    Returns when each chunk's first byte went on the line (monotonic s, as planned plus the lateness
    of its first write)."""
    sent: list[float] = []
    due_times = (t0 + t / speed for t in times)
    for due, piece, wire_start in line_slices(zip(due_times, chunks, strict=True), baud):
        wait_until(due)
        if wire_start is not None:
            sent.append(wire_start + time.monotonic() - due)
        os.write(fd, piece)
    return sent


def start_paced_writer(fd: int, times: Sequence[float], chunks: Sequence[bytes], baud: int, t0: float,
                       speed: float = 1.0) -> mp.Process:
    """``write_paced`` in its own process (forked, so it shares ``fd``), which ends with this one;
    returns the started process."""
    ctx = mp.get_context("fork")
    args = (parent_death_signal(), fd, list(times), list(chunks), baud, t0, speed)
    proc = ctx.Process(target=_write_paced_child, args=args, daemon=True)
    proc.start()
    return proc


def _write_paced_child(arm: Callable[[], None], *args: object) -> None:
    bind_to_parent(arm)
    write_paced(*args)  # type: ignore[arg-type]
