"""One way in for ports: a pyserial URL (``/dev/ttyUSB0``, a pty path, ``socket://host:port``,
``loop://``) or a python-can bus spec, and a reader that stamps each read with the arrival time of its
first byte.

The stamp is the gateway clock when the read returned minus the time the bytes took on the line at the
port's baud (10 bits a byte, 8N1), and never earlier than the end of the previous read, when the port
was found empty. It is never later than the read that delivered the bytes either: a pty, a USB adapter,
``socket://`` or a baud set wrong can deliver bytes faster than the baud carries them, and a stamp made
from the line time alone would then run ahead of the clock without bound.
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import can
import serial
import serial.serialposix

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


def set_low_latency(port: serial.SerialBase) -> str:
    """Ask the serial driver to hand bytes over at once (Linux ``ASYNC_LOW_LATENCY``, which USB-serial
    drivers such as ftdi_sio turn into a 1 ms latency timer instead of 16 ms). Returns ``"on"``, or
    ``"not supported: REASON"`` where the driver refuses it (a pty answers ENOTTY) or the port is no local
    serial device (``socket://``, ``loop://``); nothing depends on it."""
    setter = getattr(port, "set_low_latency_mode", None)
    if setter is None:
        return "not supported: not a local serial port"
    try:
        setter(True)
    except (ValueError, OSError, NotImplementedError, serial.SerialException) as e:
        return f"not supported: {_reason(e)}"
    return "on"


COARSE = 0.001  # s: first-byte stamps coarser than this are worth a warning
GRANULARITY_READS = 100  # reads before the delivery granularity is judged ...
GRANULARITY_WINDOW = 1000  # ... over the last this many


class DeliveryGranularity:
    """How coarsely a port hands its bytes over, measured from the reads: per read, the time since the
    previous read returned beyond what its own bytes took on the line (at least 0), and of those the
    10th percentile over the last ``GRANULARITY_WINDOW`` reads.

    A port that delivers bytes as they come shows about 0 (while a message is on the line, each read's
    bytes fill the wait before it); one that holds bytes back, as a USB adapter's latency timer does (16
    ms by default), shows about that period less the bytes' line time, since every read then waits for
    it. First-byte stamps (read time minus line time) are off by up to that much. Settled reads are only
    counted (``count``): the logger reads unsettled until the port is judged."""

    def __init__(self, byte_time: float) -> None:
        self.byte_time = byte_time
        self.reads = 0
        self._last: float | None = None
        self._waits: deque[float] = deque(maxlen=GRANULARITY_WINDOW)

    def add(self, t_read: float, n_bytes: int) -> None:
        """One read that returned ``n_bytes`` at ``t_read`` (s)."""
        self.reads += 1
        if self._last is not None:
            self._waits.append(max(0.0, t_read - self._last - n_bytes * self.byte_time))
        self._last = t_read

    def count(self) -> None:
        """One settled read (``TimedReader``): counted, not judged. It waits for a message's rest itself,
        so the time between reads says nothing of how the port hands bytes over."""
        self.reads += 1
        self._last = None

    @property
    def judged(self) -> bool:
        """Enough reads to give a value."""
        return len(self._waits) >= GRANULARITY_READS

    @property
    def value(self) -> float | None:
        """The granularity (s), or None before ``GRANULARITY_READS`` reads."""
        if len(self._waits) < GRANULARITY_READS:
            return None
        ordered = sorted(self._waits)
        return ordered[len(ordered) // 10]


def _reason(e: Exception) -> str:
    text = str(e.args[1] if isinstance(e, OSError) and len(e.args) > 1 else e)
    return text.splitlines()[0] if text else type(e).__name__


SETTLE_BYTES = 40  # a settled read waits until this many bytes could have come after its first ...
SETTLE_MAX = 0.02  # ... but never longer (s): a slow port's message still comes in a few reads
SETTLE_GAP = 2.0  # byte times: bytes stamped later than this after the read's end came after a pause


class TimedReader:
    """Reads what a port has and says when its first byte arrived (seconds on ``clock``).

    Stamps never decrease and are never later than the read that returned the bytes (``receive`` gives
    that delivery time too). ``bytes_read`` counts every byte read; ``last_empty`` is the last time the
    port was found empty and ``read_before_empty`` the count at that moment: every byte read since
    arrived after ``last_empty``, which bounds how fast the bytes really came (``LineRateCheck``).
    """

    def __init__(self, port: serial.SerialBase, baud: int | None = None, clock: Clock = time.monotonic,
                 max_read: int = 4096, settle: bool = False, sleep: Callable[[float], None] = time.sleep
                 ) -> None:
        self.port = port
        self.sleep = sleep  # the settle wait (on ``clock``'s time)
        baud = baud or port.baudrate
        self.baud = baud
        self.byte_time = 10.0 / baud if baud else 0.0
        self.clock = clock
        self.max_read = max_read
        # ``settle``: after the first byte of a read, wait until SETTLE_BYTES more could have come (at most
        # SETTLE_MAX) and take them in the same read, so a message comes in one or two reads, not one
        # every few bytes (``_settled``)
        self.settle = 0.0
        self.settle_reads(settle)
        self.last_empty = clock()
        self._line_free = -math.inf  # when the previous read's bytes were through the line (s)
        self.bytes_read = 0
        self.read_before_empty = 0
        self._held: tuple[bytes, float, float] | None = None  # a settled read's later bytes, see _settled
        self.settled_first: int | None = None  # bytes in when the last read woke, if it was settled
        self._first: tuple[bytes, float, float] | None = None  # a settled read ``take`` began ...
        self.settle_due: float | None = None  # ... to be ended by ``take_settled`` at this time

    def settle_reads(self, on: bool) -> None:
        """Settled reads on or off (see ``__init__``)."""
        self.settle = min(SETTLE_BYTES * self.byte_time, SETTLE_MAX) if on else 0.0

    def read(self) -> tuple[bytes, float]:
        """Block up to the port's timeout for data; return (bytes, arrival time of the first byte).
        Empty bytes when nothing came. Raises PortError when the port has gone away."""
        data, t, _ = self.receive()
        return data, t

    def receive(self) -> tuple[bytes, float, float]:
        """As ``read``, and the time the read returned the bytes (for empty bytes: when the port was
        found empty, as the stamp)."""
        self.settled_first = None
        if self._held is not None:  # bytes a settled read found after a pause: a read of their own
            held, self._held = self._held, None
            return held
        try:
            first = self.port.read(1)
            if not first:
                self._found_empty(self.clock())
                return b"", self.last_empty, self.last_empty
            waiting = self.port.in_waiting
            if self.settle:
                return self._settled(first, waiting)  # its reads raise into the except below
            rest = self.port.read(min(waiting, self.max_read - 1)) if waiting else b""
        except (serial.SerialException, OSError) as e:
            raise PortError(f"{self.port.name}: {_reason(e)}") from None
        now = self.clock()
        data = first + rest
        t_first = self._stamp(len(data), now)
        if not waiting:
            self._found_empty(now)  # the port was drained by this read
        return data, t_first, now

    def _found_empty(self, t: float) -> None:
        """The port held no more bytes at ``t``: no byte read later arrived before it."""
        self.last_empty = t
        self.read_before_empty = self.bytes_read

    def _stamp(self, n: int, now: float) -> float:
        """The first-byte time of ``n`` bytes that were in by ``now``, and the line's state after them."""
        line_time = n * self.byte_time
        # A read that waited (a busy thread, the GIL) holds more bytes, and "read time minus line time"
        # can then fall before the previous read's bytes were through; its first byte came after them.
        # Bytes that come faster than the baud (a pty, an adapter, the wrong baud) would push that bound
        # past the clock: no byte arrived after the read that returned it.
        t_first = min(max(now - line_time, self.last_empty, self._line_free), now)
        self._line_free = min(t_first + line_time, now)
        self.bytes_read += n
        return t_first

    def _settled(self, first: bytes, waiting: int) -> tuple[bytes, float, float]:
        """A settled read: the first byte and the ``waiting`` bytes behind it are stamped as any read
        (read time minus line time), then the read waits until the settle time after that first byte
        and takes what came meanwhile too. Those later bytes join the read only when they went on
        without a pause: stamped as a read of their own, they would begin within ``SETTLE_GAP`` byte
        times of the end of the first bytes on the line, so spread on from there (``drivers.stream``)
        each byte keeps about the time it would have had. Otherwise (a pause, a new message, a thread
        that woke late) they are a read of their own, returned next."""
        now = self.clock()
        n0 = self.settled_first = 1 + min(waiting, self.max_read - 1)
        t_first = self._stamp(n0, now)
        if not waiting:
            self._found_empty(now)
        wait = t_first + self.settle - now
        if wait > 0:
            self.sleep(wait)
        data = first + self.port.read(min(self.port.in_waiting, self.max_read - 1))  # all there is
        return self._settle_end(data, n0, t_first, now)

    def _settle_end(self, data: bytes, n0: int, t_first: float, now: float) -> tuple[bytes, float, float]:
        """The end of a settled read whose first ``n0`` bytes were stamped ``t_first`` at ``now``:
        ``data`` is those and what came in the wait, all read just now (see ``_settled``)."""
        later = self.clock()
        if len(data) <= n0:  # nothing came in the wait: the port was found empty
            self._found_empty(later)
            return data, t_first, later
        line_free = self._line_free
        t_more = self._stamp(len(data) - n0, later)
        if t_more > line_free + SETTLE_GAP * self.byte_time:
            self._held = (data[n0:], t_more, later)
            return data[:n0], t_first, now
        return data, t_first, later

    # -- the same reads without blocking, for one thread that waits on many ports (select) ---------------
    def fileno(self) -> int | None:
        """The port's file descriptor to wait on with ``select``, or None: a port that is no local
        device (``socket://``, ``loop://``) is read with ``receive`` only."""
        if not isinstance(self.port, serial.serialposix.Serial) or not self.port.is_open:
            return None
        return self.port.fileno()

    def take(self) -> list[tuple[bytes, float, float]]:
        """What ``receive`` returns, without blocking, once ``select`` found ``fileno`` readable: the
        bytes the port holds, stamped by the same rule. A settled reader stamps its first bytes and
        returns nothing: ``settle_due`` is then the time to call ``take_settled`` for the read. Raises
        PortError when the port has gone away (readable, and nothing to read)."""
        self.settled_first = None
        fd = self.port.fileno()
        try:
            data = os.read(fd, self.max_read)
        except BlockingIOError:
            return []
        except OSError as e:
            raise PortError(f"{self.port.name}: {_reason(e)}") from None
        if not data:
            raise PortError(f"{self.port.name}: readable with nothing to read (device disconnected?)")
        now = self.clock()
        drained = len(data) < self.max_read  # a tty's read takes all it holds up to the size asked
        if self.settle:
            n0 = self.settled_first = len(data)
            t_first = self._stamp(n0, now)
            if drained:
                self._found_empty(now)
            self._first = (data, t_first, now)
            self.settle_due = t_first + self.settle
            return []
        t_first = self._stamp(len(data), now)
        if drained:
            self._found_empty(now)
        return [(data, t_first, now)]

    def take_settled(self) -> list[tuple[bytes, float, float]]:
        """At ``settle_due``: the settled read ``take`` began, with what came in the wait (one read, or
        two when the later bytes came after a pause, as ``receive`` returns them one after the other)."""
        first = self._first
        self._first = None
        self.settle_due = None
        if first is None:
            return []
        data, t_first, now = first
        self.settled_first = n0 = len(data)
        if n0 < self.max_read:
            try:
                data += os.read(self.port.fileno(), self.max_read - n0)
            except BlockingIOError:
                pass
            except OSError as e:
                raise PortError(f"{self.port.name}: {_reason(e)}") from None
        out = [self._settle_end(data, n0, t_first, now)]
        if self._held is not None:
            out.append(self._held)
            self._held = None
        return out

    def found_empty(self, t: float) -> None:
        """``select`` found the port with nothing to read at ``t``; no settled read is under way."""
        if self._first is None:
            self._found_empty(t)

    def chunks(self, until: float | None = None) -> Iterator[tuple[bytes, float]]:
        """Each non-empty read as (bytes, arrival time of the first byte), until ``clock`` passes
        ``until`` (forever when None); the caller stops early by leaving the loop."""
        while until is None or self.clock() < until:
            data, t = self.read()
            if data:
                yield data, t


RATE_WINDOW = 1.0  # s: arrivals are judged over at least this long ...
RATE_MARGIN = 1.5  # ... and contradict the baud past this many times what the line carries ...
RATE_SLACK = 256  # ... plus this many bytes (a burst that an adapter or a late writer held back)


@dataclass(frozen=True)
class LineOverrun:
    """Bytes that came faster than a line at ``baud`` carries them: ``n_bytes`` in ``seconds``, when the
    line carries ``capacity``."""

    baud: int
    n_bytes: int
    seconds: float
    capacity: int

    def text(self, device: str) -> str:
        return (f"{device}: {self.n_bytes} bytes came in {self.seconds:.1f} s, more than the {self.capacity} "
                f"that {self.baud} baud carries: the port delivers faster than its line rate (a pty, a USB "
                "or network adapter, or the wrong baud); each read's bytes are stamped no later than the "
                "read that returned them")


class LineRateCheck:
    """Watches a ``TimedReader`` for arrivals that its baud cannot have carried.

    Every byte read since the port was found empty arrived after that moment, so over a window that
    starts there, more bytes than the line carries in the window prove the baud wrong for this port. A
    window is at least ``RATE_WINDOW`` s of reads; ``RATE_MARGIN`` and ``RATE_SLACK`` keep bytes paced at
    the right baud (a pty's writer, an adapter's bursts) from ever looking too fast.
    """

    def __init__(self, reader: TimedReader) -> None:
        self.reader = reader
        self._start = (reader.last_empty, reader.read_before_empty)

    def check(self, now: float) -> LineOverrun | None:
        """After a read that returned at ``now``: the overrun when the window's bytes contradict the
        baud, else None. A window that is judged is followed by one from the last time found empty."""
        t0, n0 = self._start
        seconds = now - t0
        r = self.reader
        if seconds < RATE_WINDOW or not r.byte_time:
            return None
        n = r.bytes_read - n0
        capacity = seconds / r.byte_time
        self._start = (r.last_empty, r.read_before_empty)
        if n > RATE_MARGIN * capacity + RATE_SLACK:
            return LineOverrun(r.baud, n, seconds, math.floor(capacity))
        return None


def open_can(spec: str, receive_own_messages: bool = False) -> can.BusABC:
    """Open a python-can bus from ``INTERFACE:CHANNEL[@BITRATE]``: ``virtual:rig``,
    ``slcan:/dev/pts/3@500000``, ``socketcan:vcan0``, ``serial:/dev/ttyUSB1``.

    python-can's ``udp_multicast`` is refused: it sends to multicast groups beyond this machine. An slcan
    channel that is a pseudo-terminal (a bench's or a simulated rig's end) is opened without python-can's
    2 s wait after opening, which is there for adapters that reset when their port opens; a frame sent
    in those 2 s would be lost to nobody's benefit.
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
    if interface == "slcan" and _is_pty(channel):
        kwargs["sleep_after_open"] = 0
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as e:
        raise PortError(f"cannot open CAN bus {spec}: {_reason(e)}") from None


def _is_pty(path: str) -> bool:
    """``path`` (a device path, through any link) is a pseudo-terminal's end."""
    return os.path.realpath(path).startswith("/dev/pts/")
