"""The port readers: read, stamp (``drivers.ports.TimedReader``: read time minus line time), hand every
read to the recorder through a queue. A thread per port sets its device up and reopens the port when it
went away; in between, one thread reads every serial port (``PortHub``, one ``select`` over them all),
so that a wake-up serves every port with bytes and the readers do not take turns at the GIL.

Items on the queue are ``Item(kind, device, t, payload)`` with ``t`` on the monotonic clock (s):

- ``Kind.RAW``, payload ``(bytes, t_read)``: one read, ``t`` = arrival of its first byte, ``t_read`` = when
  the read returned them (no stamp is later);
- ``Kind.OVERRUN``, payload ``drivers.ports.LineOverrun``: bytes came faster than the port's baud carries
  them (a pty, an adapter, the wrong baud): once per port and baud;
- ``Kind.CAN`` (device ``can``), payload ``can.Message``: one CAN frame, ``t`` = when ``recv`` returned it;
- ``Kind.SETUP``, payload ``SetupResult`` or None: what ``device_setup`` found (again after each return);
- ``Kind.LOST`` (payload the reason) and ``Kind.BACK`` (payload the url): the port went away / came back;
- ``Kind.PORT``, payload ``PortDelivery``: the port's low-latency setting and its delivery granularity
  measured from the reads (``drivers.ports.DeliveryGranularity``): when opened, once there are enough
  reads to judge, every ``GRANULARITY_EVERY`` reads, and when the reader ends;
- ``Kind.STOPPED``: the reader has ended.

Threads are enough for stamping: the stamp is taken when the read returns, and a reader waiting in
``select`` needs the GIL only for that (``benchmarks/logger_cpu.py`` measures the logger's stamp error
beside a bare reader process on the same schedule).
"""

from __future__ import annotations

import math
import os
import queue
import select
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, NamedTuple, TypeVar

import can
import serial

from drivers import ports, registry
from drivers.ports import GRANULARITY_READS, DeliveryGranularity, LineRateCheck, PortError, TimedReader
from tools.logger.device_setup import SetupResult, configure, set_up


class Kind(StrEnum):
    RAW = "raw"
    OVERRUN = "overrun"
    CAN = "can"
    SETUP = "setup"
    LOST = "lost"
    BACK = "back"
    PORT = "port"
    STOPPED = "stopped"


class Item(NamedTuple):
    """One thing a reader tells the recorder."""

    kind: Kind
    device: str
    t: float
    payload: Any


@dataclass(frozen=True)
class PortDelivery:
    """How a serial port delivers: ``low_latency`` (``"on"`` or ``"not supported: REASON"``), the
    delivery granularity (s, None until measured) over ``reads`` reads, at ``baud``."""

    low_latency: str
    granularity: float | None
    reads: int
    baud: int

    def as_dict(self) -> dict[str, Any]:
        return {"low_latency": self.low_latency, "reads": self.reads, "baud": self.baud,
                "granularity_ms": None if self.granularity is None else round(self.granularity * 1e3, 4)}


GRANULARITY_EVERY = 500  # reads between reports of a port's delivery granularity
REOPEN_EVERY = 0.2  # s between attempts to reopen a lost port
CAN_POLL = 0.05  # s: longest wait in recv, so a stop is seen
T = TypeVar("T")


class Stopped(Exception):
    """The logger is stopping: leave whatever the reader was doing."""


def reopen(opener: Callable[[], T], stop: threading.Event) -> T:
    """``opener()`` once it works, tried every ``REOPEN_EVERY`` s; Stopped when ``stop`` is set first."""
    while True:
        if stop.wait(REOPEN_EVERY):
            raise Stopped
        try:
            return opener()
        except PortError:
            continue


class SerialReader(threading.Thread):
    """Reads ``device``'s port at ``url``. With ``setup`` it first finds and configures the device
    (``device_setup``) at ``baud`` and ``rate_hz``; every read, during setup too, goes onto ``out``.
    Once set up, a ``hub`` reads the port when one is given (``PortHub``: one thread for all ports).
    Once setup is over, bytes that come faster than the port's baud carries them are reported
    (``drivers.ports.LineRateCheck``), once per baud, and ``settle`` makes reads settled (a message in
    one or two reads: ``drivers.ports.TimedReader``).
    The port is opened here, so a port that cannot be opened at start is the caller's error."""

    def __init__(self, device: str, url: str, baud: int, rate_hz: float, out: queue.SimpleQueue,
                 stop: threading.Event, setup: bool = True, settle: bool = True,
                 hub: PortHub | None = None) -> None:
        super().__init__(name=f"read {device}", daemon=True)
        # once set up, the port is read by ``hub`` (one thread for every port) when there is one; this
        # thread waits meanwhile, and takes the port back to reopen it or set the device up again
        self.hub = hub
        self._back = threading.Event()
        self._back_error: PortError | None = None
        # settled reads (``drivers.ports.TimedReader``) once set up and once the port's delivery
        # granularity is judged, which takes reads of its own (``DeliveryGranularity``)
        self.settle = settle
        self._settle_due = False
        self.device, self.url, self.baud, self.rate_hz = device, url, baud, rate_hz
        self.configured_baud = baud  # where a search starts, also after a loss in the middle of one
        self.out, self.stop, self.setup = out, stop, setup
        self.plan = registry.get(device).plan if setup else None  # NotSupported: before the port opens
        self._port = ports.open_serial(url, baud)
        self.low_latency = ports.set_low_latency(self._port)
        self._overrun_told: set[int] = set()  # the bauds an overrun was reported at
        self._judging = False  # arrivals are judged against the baud once setup is over, not in a search
        # the last time the port was found empty, set only once every read before it is on ``out``: a
        # read still to come has its first byte later (the recorder releases frames to fusion by it)
        self.quiet = -math.inf
        self._new_reader()

    def _new_reader(self) -> None:
        self._reader = TimedReader(self._port, self.baud)
        self._rate = LineRateCheck(self._reader)
        self._delivery = DeliveryGranularity(self._reader.byte_time)
        self._tell_delivery(self.clock())

    def _tell_delivery(self, t: float) -> None:
        d = self._delivery
        self.out.put(Item(Kind.PORT, self.device, t,
                          PortDelivery(self.low_latency, d.value, d.reads, self.baud)))

    # -- the Link that device_setup talks through ----------------------------------------------------
    def clock(self) -> float:
        return time.monotonic()

    def send(self, data: bytes) -> None:
        try:
            self._port.write(data)
            self._port.flush()
        except (serial.SerialException, OSError) as e:
            raise PortError(f"{self.url}: {e}") from None

    def read(self) -> tuple[bytes, float]:
        if self.stop.is_set():
            raise Stopped
        data, t, t_read = self._reader.receive()  # stamps in order, as a raw channel is read back
        if data:
            self._took(data, t, t_read, self._reader.settled_first is not None)
        self.quiet = self._reader.last_empty
        return data, t

    def _took(self, data: bytes, t: float, t_read: float, settled: bool) -> None:
        """One read onto ``out``, and what is kept of the port's reads: its delivery granularity (the
        reads that are not settled), then settled reads once it is judged, and bytes faster than the
        baud. ``quiet`` is the caller's to move on, once every read of the wake-up is on ``out``."""
        self.out.put(Item(Kind.RAW, self.device, t, (data, t_read)))
        delivery = self._delivery
        if not settled:
            delivery.add(t_read, len(data))
            if self._settle_due and delivery.judged:  # the port judged: settled from now on
                self._settle_due = False
                self._reader.settle_reads(True)
        else:
            delivery.count()
        n = delivery.reads
        if n % GRANULARITY_EVERY == 0 or n == GRANULARITY_READS + 1:  # first judged, then now and then
            self._tell_delivery(t_read)
        overrun = self._rate.check(t_read) if self._judging else None
        if overrun is not None and overrun.baud not in self._overrun_told:
            self._overrun_told.add(overrun.baud)
            self.out.put(Item(Kind.OVERRUN, self.device, t_read, overrun))

    # -- read by the hub (``PortHub``) once set up: the same reads, one thread for every port ------------
    def _stream(self) -> None:
        """Read the port until it is lost (PortError) or the logger stops (Stopped): in the hub when
        there is one and the port can be waited on with ``select``, else in this thread."""
        hub = self.hub
        if hub is not None and self._reader.fileno() is not None:
            self._back.clear()
            self._back_error = None
            hub.take(self)
            while not self._back.wait(1.0):
                if not hub.is_alive():  # it ended without handing the port back (it was stopping)
                    break
            if self._back_error is not None:
                raise self._back_error
            if self.stop.is_set():
                raise Stopped
            # the hub ended while the logger goes on (a fault of its own): read here
        while True:
            self.read()

    def _hand_back(self, error: PortError | None) -> None:
        """The hub lets the port go: lost (``error``), or the hub is ending."""
        self._back_error = error
        self._back.set()

    def _ready(self) -> None:
        """The hub found the port readable: a read, or the start of a settled one (``settle_due``)."""
        for data, t, t_read in self._reader.take():
            self._took(data, t, t_read, False)
        self.quiet = self._reader.last_empty

    def _settled(self) -> None:
        """The hub's settled read is due: its read (or two, after a pause)."""
        for k, (data, t, t_read) in enumerate(self._reader.take_settled()):
            self._took(data, t, t_read, k == 0)
        self.quiet = self._reader.last_empty

    def _empty(self, t: float) -> None:
        """The hub found the port with nothing to read at ``t``."""
        self._reader.found_empty(t)
        self.quiet = self._reader.last_empty

    def set_baud(self, baud: int) -> None:
        try:
            self._port.baudrate = baud
        except (serial.SerialException, OSError, ValueError) as e:
            raise PortError(f"{self.url}: cannot set {baud} baud: {e}") from None
        self.baud = baud
        self._new_reader()

    # -- the thread ------------------------------------------------------------------------------------
    def run(self) -> None:
        try:
            result = self._set_up(search=True)
            while True:
                try:
                    self._stream()
                except PortError as e:
                    self.out.put(Item(Kind.LOST, self.device, self.clock(), str(e)))
                    self._reopen()
                    self.out.put(Item(Kind.BACK, self.device, self.clock(), self.url))
                    if result is not None and result.state in ("answered", "interrupted"):
                        # the unit may have restarted; one that was not found yet is searched for again
                        result = self._set_up(search=result.state == "interrupted")
        except Stopped:
            pass
        finally:
            self.close()
            self._tell_delivery(self.clock())  # the last measure, for the closing record
            # wakes the recorder's blocking get: on CPython 3.11 a SimpleQueue.get(timeout) that a
            # signal interrupted was seen never to return (a logger hung after SIGINT, in 1 run of 5)
            self.out.put(Item(Kind.STOPPED, self.device, self.clock(), None))

    def _set_up(self, search: bool) -> SetupResult | None:
        self._judging = False
        self._settle_due = False
        self._reader.settle_reads(False)
        try:
            return self._set_up_device(search)
        finally:
            self._judging = True
            self._rate = LineRateCheck(self._reader)  # a window of the baud the port stays at
            # a message in one or two reads instead of one every few bytes: fewer wake-ups here and
            # fewer reads for the recorder; not during setup, whose baud changes start a new reader
            self._settle_due = self.settle

    def _set_up_device(self, search: bool) -> SetupResult | None:
        plan = self.plan
        if plan is None:
            self.out.put(Item(Kind.SETUP, self.device, self.clock(), None))
            return None
        try:
            if search:
                result = set_up(self, plan, self.configured_baud, self.rate_hz)
            else:
                result = SetupResult(self.device, self.baud, "answered")
                configure(self, plan, self.rate_hz, result)
        except PortError as e:  # lost while being set up: the loop reopens it and sets it up again
            result = SetupResult(self.device, self.baud, "interrupted", steps=[("port", str(e))])
        self.out.put(Item(Kind.SETUP, self.device, self.clock(), result))
        return result

    def _reopen(self) -> None:
        self.close()
        self._port = reopen(lambda: ports.open_serial(self.url, self.baud), self.stop)
        self.low_latency = ports.set_low_latency(self._port)
        self._new_reader()
        self._settle_due = self.settle  # once the port is judged again; a setup that follows waits too

    def close(self) -> None:
        """Close the port (a reader that is never started must be closed by its owner)."""
        try:
            self._port.close()
        except (serial.SerialException, OSError):
            pass


HUB_POLL = 0.05  # s: longest wait in select, so a stop is seen (a wake-up pipe makes it sooner)


class PortHub(threading.Thread):
    """One thread that reads every set-up serial port: it waits on them all in one ``select``, so a
    wake-up serves whichever ports have bytes and a settled read's wait is the select's timeout, not a
    sleep of its own. Each read is stamped by the port's ``TimedReader`` rule (``take``, the same stamps
    as ``receive``) and goes onto the queue through its ``SerialReader`` as before.

    A port is given by its reader (``take``) once the device is set up; a port lost (PortError) is
    handed back to its reader, which reopens it and sets the device up again; when the logger stops,
    every port is handed back."""

    def __init__(self, stop: threading.Event) -> None:
        super().__init__(name="read ports", daemon=True)
        self.stop = stop
        self._lock = threading.Lock()
        self._given: list[SerialReader] = []
        self.reading: frozenset[str] = frozenset()  # the devices whose ports it reads now
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)

    def take(self, reader: SerialReader) -> None:
        """Read ``reader``'s port from now on (called from the reader's thread)."""
        with self._lock:
            self._given.append(reader)
            self._wake()

    def wake(self) -> None:
        """Leave the select now (a port given, the logger stopping)."""
        with self._lock:
            self._wake()

    def _wake(self) -> None:
        if self._wake_w < 0:  # closed: the hub has ended
            return
        try:
            os.write(self._wake_w, b"x")
        except OSError:  # the pipe is full: a wake is pending
            pass

    def run(self) -> None:
        ports_: dict[int, SerialReader] = {}  # by file descriptor
        try:
            self._loop(ports_)
        finally:
            with self._lock:
                given, self._given = self._given, []
            self.reading = frozenset()
            for r in [*ports_.values(), *given]:
                r._hand_back(None)
            self.close()

    def _loop(self, ports_: dict[int, SerialReader]) -> None:
        wake_r, clock, stop = self._wake_r, time.monotonic, self.stop
        while not stop.is_set():
            if self._given:
                with self._lock:
                    given, self._given = self._given, []
                for r in given:
                    fd = r._reader.fileno()
                    if fd is None:
                        r._hand_back(None)
                    else:
                        ports_[fd] = r
                self._note_reading(ports_)
            now = clock()
            wait = HUB_POLL
            fds = [wake_r]
            for fd, r in ports_.items():
                due = r._reader.settle_due
                if due is None:
                    fds.append(fd)
                elif due - now < wait:
                    wait = due - now
            before = clock()
            ready = select.select(fds, [], [], max(wait, 0.0))[0]
            now = clock()
            lost: list[tuple[int, PortError]] = []
            for fd, r in ports_.items():
                try:
                    if r._reader.settle_due is not None:
                        if r._reader.settle_due <= now:
                            r._settled()
                    elif fd in ready:
                        r._ready()
                    else:  # empty when select looked, after ``before``: ``now`` may be later than
                        # bytes that came while this thread waited for the GIL to return
                        r._empty(before)
                except PortError as e:
                    lost.append((fd, e))
            if lost:
                gone = [(ports_.pop(fd), e) for fd, e in lost]
                self._note_reading(ports_)
                for r, e in gone:
                    r._hand_back(e)
            if wake_r in ready:
                try:
                    os.read(wake_r, 4096)
                except (BlockingIOError, OSError):
                    pass

    def _note_reading(self, ports_: dict[int, SerialReader]) -> None:
        self.reading = frozenset(r.device for r in ports_.values())

    def close(self) -> None:
        """Close the wake-up pipe (a hub that is never started must be closed by its owner)."""
        with self._lock:
            for fd in (self._wake_r, self._wake_w):
                if fd >= 0:
                    os.close(fd)
            self._wake_r = self._wake_w = -1


class CanReader(threading.Thread):
    """Receives from the python-can bus ``spec`` (``drivers.ports.open_can``); reopens it when it fails."""

    def __init__(self, spec: str, out: queue.SimpleQueue, stop: threading.Event) -> None:
        super().__init__(name="read can", daemon=True)
        self.spec, self.out, self.stop = spec, out, stop
        self.bus: can.BusABC | None = ports.open_can(spec)

    def run(self) -> None:
        try:
            self.out.put(Item(Kind.SETUP, "can", time.monotonic(), None))
            while not self.stop.is_set():
                try:
                    msg = self.bus.recv(CAN_POLL) if self.bus is not None else None
                except (can.CanError, serial.SerialException, OSError, ValueError) as e:
                    self.out.put(Item(Kind.LOST, "can", time.monotonic(), str(e).splitlines()[0]))
                    self._reopen()
                    self.out.put(Item(Kind.BACK, "can", time.monotonic(), self.spec))
                    continue
                if msg is not None:
                    self.out.put(Item(Kind.CAN, "can", time.monotonic(), msg))
        except Stopped:
            pass
        finally:
            self.close()
            self.out.put(Item(Kind.STOPPED, "can", time.monotonic(), None))  # as SerialReader.run says

    def _reopen(self) -> None:
        self.close()
        self.bus = reopen(lambda: ports.open_can(self.spec), self.stop)

    def close(self) -> None:
        """Shut the bus down (a reader that is never started must be closed by its owner)."""
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except (can.CanError, serial.SerialException, OSError):
                pass
            self.bus = None
