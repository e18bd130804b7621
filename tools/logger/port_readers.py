"""One reader thread per port: read, stamp (``drivers.ports.TimedReader``: read time minus line time),
hand every read to the recorder through a queue; set the device up first; reopen a port that went away.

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
import queue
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
    Once setup is over, bytes that come faster than the port's baud carries them are reported
    (``drivers.ports.LineRateCheck``), once per baud, and ``settle`` makes reads settled (a message in
    one or two reads: ``drivers.ports.TimedReader``).
    The port is opened here, so a port that cannot be opened at start is the caller's error."""

    def __init__(self, device: str, url: str, baud: int, rate_hz: float, out: queue.SimpleQueue,
                 stop: threading.Event, setup: bool = True, settle: bool = True) -> None:
        super().__init__(name=f"read {device}", daemon=True)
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
        if not data:
            self.quiet = self._reader.last_empty
        else:
            self.out.put(Item(Kind.RAW, self.device, t, (data, t_read)))
            if self._reader.settled_first is None:
                self._delivery.add(t_read, len(data))
                if self._settle_due and self._delivery.judged:  # the port judged: settled from now on
                    self._settle_due = False
                    self._reader.settle_reads(True)
            else:
                self._delivery.count()
            n = self._delivery.reads
            if n % GRANULARITY_EVERY == 0 or n == GRANULARITY_READS + 1:  # first judged, then now and then
                self._tell_delivery(t_read)
            overrun = self._rate.check(t_read) if self._judging else None
            if overrun is not None and overrun.baud not in self._overrun_told:
                self._overrun_told.add(overrun.baud)
                self.out.put(Item(Kind.OVERRUN, self.device, t_read, overrun))
            self.quiet = self._reader.last_empty
        return data, t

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
                    while True:
                        self.read()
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
