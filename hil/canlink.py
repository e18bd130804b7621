"""CAN between processes without SocketCAN: python-can's ``slcan`` interface over pty pairs, with the
adapter side emulated.

``SlcanHub`` plays the USB-CAN adapters: each host opens one pty end with python-can's slcan bus (the
serial-line protocol of common adapters, Lawicel / CANable style) and the hub, in a process of its own,
answers the adapter commands (``O``/``L`` open, ``C`` close, ``S0``-``S8`` bit rate, ``sxxyy`` bit timing
register, ``V`` version, ``N`` serial number, ``F`` status, ``Z`` timestamps) and relays every frame a
host sends (``t``/``T``/``r``/``R`` and the FD forms ``d``/``D``/``b``/``B``) to every other host whose
channel is open: one virtual bus joining two or more pty ends. Frames take the bus one at a time, for
their bit count at the sender's bit rate (``frame_bits``), so a burst arrives spread as on a wire. A
frame sent while the sender's channel is closed or listen-only is refused with BEL, and a frame for a host
that has stopped reading is dropped and reported by ``F`` (data overrun), as an adapter does.

Where the kernel has AF_CAN, ``socketcan`` on a ``vcan`` interface is the other way (``has_socketcan``);
this machine has none. python-can's ``udp_multicast`` is never used: it sends beyond this machine.
"""

from __future__ import annotations

import heapq
import itertools
import multiprocessing as mp
import os
import select
import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from hil.replay import open_bus
from hil.vserial import PtyPair, bind_to_parent, parent_death_signal

OK = b"\r"
ERROR = b"\a"
VERSION = b"V1013"  # hardware 1.0, software 1.3: what python-can's get_version reads as (10, 13)
SERIAL_NUMBER = b"NA1B2"
MAX_LINE = 200  # an slcan line is at most 1 + 8 + 1 + 128 + 4 characters (FD extended, timestamp)
FRAME_COMMANDS = b"tTrRdDbB"
OVERRUN_FLAG = 0x08  # Lawicel status flags: data overrun
BITRATES = {ord(c): rate for c, rate in zip("012345678", (10_000, 20_000, 50_000, 100_000, 125_000, 250_000,
                                                         500_000, 800_000, 1_000_000), strict=True)}


@dataclass
class _Channel:
    """One host's adapter state as the hub keeps it."""

    fd: int
    buf: bytearray = field(default_factory=bytearray)
    mode: str = "closed"  # closed, open, listen
    timestamps: bool = False
    bitrate: int = 500_000  # bit/s, set by S<n>
    overrun: bool = False  # a frame was dropped because the host was not reading; F reports it once


def reply(ch: _Channel, line: bytes) -> tuple[bytes, bytes | None]:
    """Answer one command line (without its CR) from a host: (reply to the host, frame line to relay to
    the others or None)."""
    cmd = line[:1]
    if not line:
        return OK, None
    if cmd in (b"O", b"L") and len(line) == 1:
        if ch.mode != "closed":
            return ERROR, None
        ch.mode = "open" if cmd == b"O" else "listen"
        return OK, None
    if cmd == b"C" and len(line) == 1:
        ch.mode = "closed"
        return OK, None
    if cmd == b"S" and len(line) == 2 and line[1] in BITRATES:
        if ch.mode != "closed":
            return ERROR, None
        ch.bitrate = BITRATES[line[1]]
        return OK, None
    if cmd == b"s" and len(line) == 5 and _is_hex(line[1:]):
        return (OK if ch.mode == "closed" else ERROR), None
    if cmd == b"Y" and len(line) == 2:  # CANable 2 FD data bit rate
        return (OK if ch.mode == "closed" else ERROR), None
    if cmd == b"V" and len(line) == 1:
        return VERSION + OK, None
    if cmd == b"N" and len(line) == 1:
        return SERIAL_NUMBER + OK, None
    if cmd == b"F" and len(line) == 1:
        if ch.mode == "closed":
            return ERROR, None
        flags, ch.overrun = (OVERRUN_FLAG if ch.overrun else 0), False
        return b"F%02X" % flags + OK, None
    if cmd == b"Z" and line[1:] in (b"0", b"1"):
        ch.timestamps = line[1:] == b"1"
        return OK, None
    if cmd and cmd in FRAME_COMMANDS and _frame_ok(line):
        if ch.mode != "open":
            return ERROR, None
        return (b"Z" if cmd in b"TRDB" else b"z") + OK, line
    return ERROR, None


def _is_hex(text: bytes) -> bool:
    try:
        int(text, 16)
    except ValueError:
        return False
    return True


def _frame_ok(line: bytes) -> bool:
    """A well-formed frame line: id of 3 or 8 hex digits, a length code, then its data bytes in hex."""
    extended = line[:1] in b"TRDB"
    n_id = 8 if extended else 3
    head = line[1:1 + n_id + 1]
    if len(head) != n_id + 1 or not _is_hex(head):
        return False
    ident = int(head[:-1], 16)
    if ident > (0x1FFFFFFF if extended else 0x7FF):
        return False
    code = int(head[-1:], 16)
    fd = line[:1] in b"dDbB"
    if not fd and code > 8:
        return False
    n_data = can.util.CAN_FD_DLC[code] if fd else code
    data = line[1 + n_id + 1:]
    if line[:1] in b"rR":
        return not data
    return len(data) == 2 * n_data and (not data or _is_hex(data))


def frame_bits(line: bytes) -> int:
    """Bits a frame line's frame holds on the bus, without stuff bits: 47 + 8 per data byte for an 11-bit
    id, 67 + 8 per byte for a 29-bit one (FD data counted at the nominal rate too: an upper bound)."""
    extended = line[:1] in b"TRDB"
    n_hex = len(line) - (1 + (8 if extended else 3) + 1)
    return (67 if extended else 47) + 4 * n_hex


MODES = {"closed": 0, "open": 1, "listen": 2}


def _serve_bound(arm: Any, fds: list[int], stop_fd: int, modes: Any = None) -> None:
    """``_serve`` in the hub's forked process, which ends with its parent and at its own SIGTERM."""
    bind_to_parent(arm)
    _serve(fds, stop_fd, modes)


def _serve(fds: list[int], stop_fd: int, modes: Any = None) -> None:
    """The hub's loop: read each host's lines, answer them, and put frames on the bus one after the
    other at the sender's bit rate: each reaches the other open channels when its last bit would.
    ``modes`` (shared, one a channel): each channel's state as ``MODES`` numbers it, kept up to date."""
    chans = [_Channel(fd) for fd in fds]
    by_fd = {c.fd: c for c in chans}
    on_bus: list[tuple[float, int, bytes, int]] = []  # (delivery time, order, frame, sender), a heap
    bus_free = 0.0
    order = itertools.count()
    while True:
        wait = max(0.0, on_bus[0][0] - time.monotonic()) if on_bus else None
        ready, _, _ = select.select([*by_fd, stop_fd], [], [], wait)
        if stop_fd in ready:
            return
        while on_bus and on_bus[0][0] <= time.monotonic():
            _, _, frame, sender = heapq.heappop(on_bus)
            _relay(chans, chans[sender], frame)
        for fd in ready:
            ch = by_fd[fd]
            try:
                data = os.read(fd, 4096)
            except OSError:  # the host closed its end; the pty stays ours
                continue
            frames, bus_free = take(ch, data, bus_free, time.monotonic())
            if modes is not None:
                modes[chans.index(ch)] = MODES[ch.mode]
            for t, frame in frames:
                heapq.heappush(on_bus, (t, next(order), frame, chans.index(ch)))


def take(ch: _Channel, data: bytes, bus_free: float, now: float,
         answer_with: Callable[[_Channel, bytes], object] | None = None
         ) -> tuple[list[tuple[float, bytes]], float]:
    """A host's bytes read at ``now`` (monotonic s): each whole line (up to its CR) answered
    (``answer_with``, default ``answer``), and each frame line put on the bus after the one before it
    (``bus_free``: when the bus is free of it), for its bits at the channel's bit rate. Returns the frames
    with the time their last bit leaves the bus, and when the bus is free. A line longer than an slcan
    line can be (garbage without a CR) is dropped with BEL, as an adapter drops it."""
    say = answer if answer_with is None else answer_with
    ch.buf += data
    frames = []
    while (end := ch.buf.find(OK)) >= 0:
        line = bytes(ch.buf[:end])
        del ch.buf[:end + 1]
        text, frame = reply(ch, line)
        say(ch, text)
        if frame is not None:
            bus_free = max(bus_free, now) + frame_bits(frame) / ch.bitrate
            frames.append((bus_free, frame))
    if len(ch.buf) > MAX_LINE:
        ch.buf.clear()
        say(ch, ERROR)
    return frames, bus_free


def answer(ch: _Channel, data: bytes) -> bool:
    """An answer to ``ch``'s host, dropped (False, the channel's overrun set) when the host has stopped
    reading: a unit that only sends (python-can's slcan bus reads its port only in ``recv``) leaves every
    acknowledgement unread, and a blocking write would stop the whole bus once its pty is full."""
    if not data:
        return True
    if not select.select([], [ch.fd], [], 0)[1]:
        ch.overrun = True
        return False
    _write(ch.fd, data)
    return True


def _relay(chans: Sequence[_Channel], sender: _Channel, frame: bytes) -> None:
    stamp = b"%04X" % (int(time.monotonic() * 1000) % 60000)  # Lawicel: ms within the minute
    for other in chans:
        if other is sender or other.mode == "closed":
            continue
        if not select.select([], [other.fd], [], 0)[1]:
            other.overrun = True  # its host stopped reading: drop, as an adapter's full buffer does
            continue
        _write(other.fd, frame + (stamp if other.timestamps else b"") + OK)


def _write(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


class SlcanHub:
    """``n`` slcan adapter ends on one virtual bus. Hosts open ``paths[i]`` (``bus(i)`` here, or
    ``bus_kwargs(i)`` in another process); the hub runs in its own process until ``close()``."""

    def __init__(self, n: int = 2) -> None:
        if n < 2:
            raise ValueError("a bus joins at least two ends")
        self.ptys = [PtyPair() for _ in range(n)]
        self.paths = [p.path for p in self.ptys]
        self._stop_r, self._stop_w = os.pipe()
        ctx = mp.get_context("fork")
        self._modes = ctx.Array("b", n, lock=False)
        self._proc = ctx.Process(target=_serve_bound, args=(parent_death_signal(),
                                                            [p.master for p in self.ptys], self._stop_r,
                                                            self._modes),
                                 daemon=True, name="navhil-slcan-hub")
        self._proc.start()

    def is_open(self, i: int) -> bool:
        """Whether host ``i`` has opened its channel (``O`` or ``L``): a unit that opened the pty may still
        be setting its adapter up (python-can waits two seconds after opening the port by default)."""
        return self._modes[i] != MODES["closed"]

    def bus_kwargs(self, i: int, bitrate: int | None = 500000) -> dict[str, Any]:
        """Keyword arguments of ``can.Bus`` for end ``i`` (no two-second wait after open: no USB device
        to settle)."""
        kw: dict[str, Any] = {"interface": "slcan", "channel": self.paths[i], "sleep_after_open": 0}
        if bitrate is not None:
            kw["bitrate"] = bitrate
        return kw

    def bus(self, i: int, bitrate: int | None = 500000) -> can.BusABC:
        """Open end ``i`` with python-can's slcan interface in this process, once the hub has opened
        the channel."""
        return open_bus(self.bus_kwargs(i, bitrate))

    def close(self) -> None:
        if self._proc.is_alive():
            os.write(self._stop_w, b"x")
            self._proc.join(5.0)
        for fd in (self._stop_r, self._stop_w):
            os.close(fd)
        for p in self.ptys:
            p.close()

    def __enter__(self) -> SlcanHub:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def has_socketcan() -> tuple[bool, str]:
    """Whether this kernel has AF_CAN (SocketCAN), and why not when it has not."""
    family = getattr(socket, "AF_CAN", None)
    if family is None:
        return False, "this Python has no socket.AF_CAN"
    try:
        socket.socket(family, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as e:
        return False, f"no SocketCAN in this kernel ({e.strerror})"
    return True, ""


def vcan_kwargs(channel: str = "vcan0") -> dict[str, Any]:
    """Keyword arguments of ``can.Bus`` for a SocketCAN ``vcan`` interface (where ``has_socketcan()``;
    the interface is made with ``ip link add dev vcan0 type vcan``)."""
    return {"interface": "socketcan", "channel": channel, "receive_own_messages": False}
