"""Ports -> frames -> capture: the logger's flow (docs/architecture.md#data-flow), with live fusion and CAN
output.

``Recorder`` holds the step functions: ``raw`` (one read of a device: into the raw channel, through the
registry decoder at the recorded baud, the frames on), ``can`` (one CAN frame, through the J1939
decoder) and ``frame`` (a decoded frame: into its channel, into the navigator, solutions to ``/nav/*``
and the CAN output). A batch run feeds a capture's raw channels through the same steps and gets the same
frames, because ``tools.capture.reader.Capture.frames`` decodes with the same decoders at the same baud.

``record`` runs a live session: one reader thread per port (``tools.logger.port_readers``) sets its device up
and queues every read; the capture is opened once every device has been set up (so its metadata holds
the baud each was found at) and the reads queued meanwhile go in first; then it drains the queue,
flushes every second, reports a status line, and closes the capture when told to stop.
"""

from __future__ import annotations

import heapq
import json
import math
import os
import queue
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from drivers import j1939, ports, registry
from drivers.frames import Frame, GpsFrame, ImuFrame, SolutionFrame
from tools.capture import CAN_DEVICE, CaptureError
from tools.capture.writer import CaptureWriter
from tools.errors import UserError
from tools.logger.device_setup import SetupResult
from tools.logger.port_readers import CanReader, Item, Kind, SerialReader
from tools.logger.status import DeviceState, Status, decoder_errors

if TYPE_CHECKING:
    from tools.logger.live_view import LiveView

FLUSH_EVERY = 1.0  # s: what a crash may lose at most
STATUS_EVERY = 1.0  # s
JOIN_TIMEOUT = 2.0  # s a reader may take to leave its read
BATCH = 256  # queue items handled between looks at the clock
# Frames reach the navigator in the order of their first byte, as a batch run over the capture feeds
# them, not in the order they were completed: a #20 takes 40 ms on its line while IMU packets finish
# beside it. Held this long (s), a frame has been completed and read before anything stamped later goes.
FUSE_DELAY = 0.1


def make_navigator(method: str, mount: Sequence[Sequence[float]] | None = None,
                   declination_deg: float = 0.0, imu_rate_hz: float | None = None) -> Any | None:
    """``Navigator(method, NavConfig(mount, declination))``, its kernels loaded first (a run at rest,
    ``fusion.navigator.warm``) so that no compile or cache load lands in the live loop; None for
    ``method == "none"``.
    ``mount``: C_s^b, sensor -> body (rows); None keeps the navigator's IMU-440 default.
    ``imu_rate_hz``: the rate the IMU was configured to (None: the navigator's 100 Hz)."""
    if method == "none":
        return None
    from fusion import methods  # numba and scipy: loaded only when the logger fuses
    from fusion import navigator as nav

    if not methods.known(method):
        raise UserError(f"unknown method {method!r} (known: none, {', '.join(methods.names())})")
    kwargs = {"declination": math.radians(declination_deg)}
    if mount is not None:
        kwargs["mount"] = tuple(tuple(float(x) for x in row) for row in mount)
    config = nav.NavConfig(**kwargs)
    if imu_rate_hz is not None and imu_rate_hz != config.imu_rate:
        config = config.at_rate(imu_rate_hz)
    try:
        nav.warm(method, config)
    except Exception as e:  # the method cannot run on a unit at rest: say so before any port is opened
        raise UserError(f"method {method} failed on its start-up run: {type(e).__name__}: {e}") from None
    return nav.Navigator(method, config)


def _solutions(out: SolutionFrame | Iterable[SolutionFrame] | None) -> list[SolutionFrame]:
    if out is None:
        return []
    if isinstance(out, SolutionFrame):
        return [out]
    return list(out)


class CanOut:
    """The gateway's J1939 output: each IMU-440 sample (ARI + ACCS) and each solution (VP1 + VDS)."""

    def __init__(self, spec: str) -> None:
        self.bus = ports.open_can(spec)
        self.sent = 0
        self.failed = 0
        self.last_error = ""

    def send(self, messages: Iterable[can.Message]) -> None:
        for m in messages:
            try:
                self.bus.send(m)
                self.sent += 1
            except (can.CanError, OSError) as e:  # a full bus or a lost adapter costs output, not the log
                self.failed += 1
                self.last_error = str(e).splitlines()[0] if str(e) else type(e).__name__

    def imu(self, f: ImuFrame) -> None:
        self.send(j1939.imu_messages(f))

    def solution(self, s: SolutionFrame) -> None:
        speed = math.hypot(s.vel_enu[0], s.vel_enu[1])
        self.send(j1939.solution_messages(s.lat, s.lon, s.heading, speed, s.height, s.pitch, s.t))

    def close(self) -> None:
        self.bus.shutdown()


class Recorder:
    """The step functions from port bytes to a capture. ``bauds``: device -> line rate of its raw
    channel (the decoder spreads a read's bytes over their line time)."""

    def __init__(self, writer: CaptureWriter, bauds: Mapping[str, int], navigator: Any | None = None,
                 can_out: CanOut | None = None) -> None:
        self.writer = writer
        self.decoders = {d: registry.get(d).decoder(b) for d, b in bauds.items()}
        self.j1939 = j1939.Decoder()
        self.navigator = navigator
        self.can_out = can_out
        self.frames: dict[str, int] = {}
        self.solutions = 0
        self.last_fix: GpsFrame | None = None
        # One IMU drives the INS: the IMU-440 when it is logged, else a J1939 IMU on the CAN bus. The
        # bus's other frames (another gateway's VP1, wheel speed) are logged, not fused.
        self.can_imu = "imu440" not in self.decoders
        self._to_fuse: list[tuple[float, int, Frame]] = []  # heap by first-byte time
        self._n_fused = 0
        self.fusion_failed: str | None = None

    def raw(self, device: str, t: float, data: bytes, t_read: float | None = None) -> None:
        """One read of ``device``'s port, first byte at ``t`` (s), returned by the read at ``t_read``
        (s; None when unknown): the capture keeps both, and the decoder spreads the bytes no later."""
        for f in self.writer.read(device, self.decoders[device], t, data, t_read):
            self._route(f, device)

    def can(self, t: float, msg: can.Message) -> None:
        """One CAN frame received at ``t`` (s)."""
        for f in self.writer.can_read(self.j1939, t, msg):
            self._route(f, CAN_DEVICE)

    def _route(self, f: Frame, source: str) -> None:
        """A decoded frame from port ``source``, already in the capture: counted, sent on, queued for
        fusion."""
        self.frames[source] = self.frames.get(source, 0) + 1
        from_can = source == CAN_DEVICE
        if isinstance(f, GpsFrame) and not from_can:
            self.last_fix = f
        if self.can_out is not None and isinstance(f, ImuFrame) and not from_can:
            self.can_out.imu(f)
        if self.navigator is None or (from_can and not (self.can_imu and isinstance(f, ImuFrame))):
            return
        heapq.heappush(self._to_fuse, (f.t, self._n_fused, f))
        self._n_fused += 1

    def fuse(self, now: float) -> None:
        """Step the navigator through the frames stamped before ``now - FUSE_DELAY``, in time order.
        A navigator that fails is switched off with one line in /diagnostics: recording goes on."""
        while self.navigator is not None and self._to_fuse and self._to_fuse[0][0] <= now - FUSE_DELAY:
            t, _, f = heapq.heappop(self._to_fuse)
            try:
                solutions = _solutions(self.navigator.step(f))
            except Exception as e:  # a fusion bug must not cost the recording
                self.fusion_failed = f"live fusion stopped at t = {t:.3f} s: {type(e).__name__}: {e}"
                self.writer.log(t, "error", self.fusion_failed, "fusion")
                self.navigator = None
                self._to_fuse.clear()
                return
            for s in solutions:
                self._solution(s)

    def _solution(self, s: SolutionFrame) -> None:
        self.writer.solution(s)
        self.solutions += 1
        if self.can_out is not None:
            self.can_out.solution(s)

    def finish(self) -> None:
        """End of the session: frames still held by a decoder go in."""
        for device, dec in self.decoders.items():
            for f in self.writer.finish_decoder(dec):
                self._route(f, device)
        for f in self.writer.finish_decoder(self.j1939):
            self._route(f, CAN_DEVICE)
        self.fuse(math.inf)
        if self.navigator is not None:
            for s in _solutions(self.navigator.finish()):
                self._solution(s)

    def stats(self) -> dict[str, dict[str, Any]]:
        out = {d: dec.stats.as_dict() for d, dec in self.decoders.items()}
        out[CAN_DEVICE] = self.j1939.stats.as_dict()
        return out

    def fix_text(self) -> str:
        f = self.last_fix
        if f is None:
            return "none"
        return f.mode + (f" {f.sats} sv" if f.sats is not None else "")


@dataclass(frozen=True)
class PortSpec:
    """One serial device of a session: its port, configured baud and output rate (Hz)."""

    url: str
    baud: int
    rate_hz: float


@dataclass
class Session:
    """What ``record`` runs: devices by registry name, optional CAN input and output buses, the
    output path, an optional duration (s) and the metadata to store beside the devices."""

    output: Path
    devices: dict[str, PortSpec]
    can: str | None = None
    can_out: str | None = None
    duration: float | None = None
    setup: bool = True
    navigator: Any | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    live: LiveView | None = None  # serves the recording to Foxglove (navhil log --live); its maker closes it


@dataclass
class _Gap:
    device: str
    t_lost: float
    reason: str
    t_back: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"device": self.device, "lost": self.t_lost, "back": self.t_back, "reason": self.reason,
                "seconds": None if self.t_back is None else self.t_back - self.t_lost}


Report = Callable[[str], None]


class _Live:
    """The state of a running session on top of its Recorder: setup results, gaps, states."""

    def __init__(self, session: Session, results: dict[str, SetupResult | None], report: Report) -> None:
        self.session = session
        self.results = results
        self.report = report
        self.gaps: list[_Gap] = []
        self.states = {d: "ok" if r is None or r.state != "silent" else "silent" for d, r in results.items()}
        origin_ns = time.time_ns() - time.monotonic_ns()  # capture clock = monotonic s, log times POSIX
        tap = session.live.tap() if session.live is not None else None
        self.writer = CaptureWriter(session.output, self._metadata(), origin_ns, recoverable=True, tap=tap)
        self.can_out: CanOut | None = None
        try:
            self.can_out = CanOut(session.can_out) if session.can_out else None
        except ports.PortError:
            self.writer.discard()
            raise
        bauds = {d: self._baud(d) for d in session.devices}
        self.recorder = Recorder(self.writer, bauds, session.navigator, self.can_out)

    def _baud(self, device: str) -> int:
        r = self.results.get(device)
        return r.baud if r is not None else self.session.devices[device].baud

    def _metadata(self) -> dict[str, Any]:
        devices: dict[str, Any] = {}
        not_set_up = "stopped before setup ended" if self.session.setup else "not set up (--no-setup)"
        for d, spec in self.session.devices.items():
            r = self.results.get(d)
            settings = {"rate_hz": spec.rate_hz, **({"packet": "S1"} if d == "imu440" else {})}
            devices[d] = {"port": spec.url, "baud": self._baud(d), "configured_baud": spec.baud,
                          "settings": settings,
                          "setup": r.as_dict() if r is not None else not_set_up}
        if self.session.can:
            devices[CAN_DEVICE] = {"bus": self.session.can}
        return {"source": "log", "devices": devices, **self.session.metadata}

    def handle(self, item: Item) -> None:
        kind, device, t, payload = item
        if kind is Kind.RAW:
            data, t_read = payload
            self.recorder.raw(device, t, data, t_read)
        elif kind is Kind.CAN:
            self.recorder.can(t, payload)
        elif kind is Kind.SETUP:
            if payload is not None:
                self.results[device] = payload  # the latest (after a return) goes into the closing record
                ok = payload.state == "answered" and payload.configured
                self.writer.log(t, "info" if ok else "warning",
                                payload.summary(self.session.devices[device].baud), device)
        elif kind is Kind.OVERRUN:
            text = payload.text(device)
            self.writer.log(t, "warning", text, device)
            self.report(text)
        elif kind is Kind.LOST:
            self.gaps.append(_Gap(device, t, payload))
            self.states[device] = "lost"
            text = f"{device}: port lost ({payload}); reopening it when it returns"
            self.writer.log(t, "warning", text, device)
            self.report(text)
        elif kind is Kind.BACK:
            gap = next((g for g in reversed(self.gaps) if g.device == device and g.t_back is None), None)
            seconds = 0.0
            if gap is not None:
                gap.t_back = t
                seconds = t - gap.t_lost
            self.states[device] = "ok"
            text = f"{device}: port {payload} back after {seconds:.2f} s"
            self.writer.log(t, "info", text, device)
            self.report(text)

    def device_states(self) -> dict[str, DeviceState]:
        out = {}
        for d, dec in self.recorder.decoders.items():
            out[d] = DeviceState(self.recorder.frames.get(d, 0), decoder_errors(dec.stats), self.states[d])
        if self.session.can:
            out[CAN_DEVICE] = DeviceState(self.recorder.frames.get(CAN_DEVICE, 0),
                                          decoder_errors(self.recorder.j1939.stats),
                                          self.states.get(CAN_DEVICE, "ok"))
        return out

    def close(self, t: float) -> Path:
        self.recorder.finish()
        for g in self.gaps:
            if g.t_back is None:
                self.writer.log(t, "warning", f"{g.device}: port still lost at the end", g.device)
        summary = {"gaps": [g.as_dict() for g in self.gaps],
                   "setup": {d: r.as_dict() if r is not None else None for d, r in self.results.items()},
                   "decoders": self.recorder.stats(), "solutions": self.recorder.solutions}
        if self.can_out is not None:
            summary["can_out"] = {"sent": self.can_out.sent, "failed": self.can_out.failed,
                                  "last_error": self.can_out.last_error}
            self.can_out.close()
        self.writer.add_metadata("log", {k: json.dumps(v) for k, v in summary.items()})
        return self.writer.close()


def _start_readers(session: Session, out: queue.SimpleQueue,
                   stop: threading.Event) -> list[SerialReader | CanReader]:
    readers: list[SerialReader | CanReader] = []
    try:
        for d, spec in session.devices.items():
            readers.append(SerialReader(d, spec.url, spec.baud, spec.rate_hz, out, stop, session.setup))
        if session.can:
            readers.append(CanReader(session.can, out, stop))
    except ports.PortError:
        for r in readers:
            r.close()
        raise
    for r in readers:
        r.start()
    return readers


def _stop(readers: list[SerialReader | CanReader], stop: threading.Event) -> None:
    stop.set()
    for r in readers:
        r.join(JOIN_TIMEOUT)


def _drain(q: queue.SimpleQueue, handle: Callable[[Any], None], limit: int | None = None) -> None:
    n = 0
    while limit is None or n < limit:
        try:
            item = q.get_nowait()
        except queue.Empty:
            return
        handle(item)
        n += 1


def record(session: Session, stop: threading.Event, report: Report, status: Report | None = None) -> Path:
    """Run ``session`` until ``stop`` is set or its duration has passed; returns the capture's path.
    ``report`` gets the lines worth a user's eye (setup results, port events), ``status`` a status line
    every second. A failing write (a full disk) stops the session with CaptureError: the ``.part``
    file keeps everything up to the last flush."""
    q: queue.SimpleQueue = queue.SimpleQueue()
    st = Status(time.monotonic())  # the reads of the setup phase count in the first rates
    readers = _start_readers(session, q, stop)
    early: list[Item] = []
    results: dict[str, SetupResult | None] = {}
    waiting = set(session.devices) | ({CAN_DEVICE} if session.can else set())
    while waiting and not stop.is_set():  # reads queued during setup go in once the capture is open
        try:
            item = q.get(timeout=0.1)
        except queue.Empty:
            continue
        early.append(item)
        if item.kind is Kind.SETUP:
            waiting.discard(item.device)
            if item.payload is not None:
                results[item.device] = item.payload
                report(item.payload.summary(session.devices[item.device].baud))
    for d in session.devices:
        results.setdefault(d, None)
    try:
        live = _Live(session, results, report)
    except (CaptureError, ports.PortError):
        _stop(readers, stop)
        raise
    try:
        for item in early:
            live.handle(item)
        del early
        t_start = time.monotonic()
        end = math.inf if session.duration is None else t_start + session.duration
        next_flush = t_start + FLUSH_EVERY
        next_status = t_start + STATUS_EVERY
        fusion_reported = False
        while not stop.is_set():
            now = time.monotonic()
            if now >= end:
                break
            try:
                live.handle(q.get(timeout=min(0.1, max(end - now, 0.0))))
            except queue.Empty:
                pass
            _drain(q, live.handle, BATCH)
            now = time.monotonic()
            live.recorder.fuse(now)
            if live.recorder.fusion_failed and not fusion_reported:
                report(live.recorder.fusion_failed)
                fusion_reported = True
            if now >= next_flush:
                live.writer.flush()
                next_flush = now + FLUSH_EVERY
            if (status is not None or session.live is not None) and now >= next_status:
                size = os.path.getsize(live.writer.part)
                states = live.device_states()
                if status is not None:
                    status(st.line(now, states, live.recorder.fix_text(), live.recorder.solutions, size))
                if session.live is not None:
                    session.live.status(now, live.writer.part, size, states, live.recorder.fix_text(),
                                        live.recorder.solutions)
                next_status += STATUS_EVERY * max(1, math.floor((now - next_status) / STATUS_EVERY) + 1)
        _stop(readers, stop)
        _drain(q, live.handle)
        return live.close(time.monotonic())
    except CaptureError as e:
        _stop(readers, stop)
        try:
            live.writer.abandon()
        except OSError:  # closing flushes once more into the full disk; the file is closed all the same
            pass
        if live.can_out is not None:
            live.can_out.close()
        raise CaptureError(f"{e}: logging stopped; {live.writer.part} keeps everything up to the last "
                           "flush (complete it with navhil recover)") from None
    except BaseException:  # anything else (a bug, a second Ctrl-C): stop reading, keep the .part
        _stop(readers, stop)
        live.writer.abandon()
        raise
