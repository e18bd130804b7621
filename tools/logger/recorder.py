"""Ports -> frames -> capture: the logger's flow (docs/architecture.md#data-flow), with live fusion and CAN
output.

``Recorder`` holds the step functions: ``raw`` (one read of a device: into the raw channel, through the
registry decoder at the recorded baud, the frames on), ``can`` (one CAN frame, through the J1939
decoder) and ``frame`` (a decoded frame: into its channel, into the navigator, solutions to ``/nav/*``
and the CAN output). A batch run feeds a capture's raw channels through the same steps and gets the same
frames, because ``tools.capture.reader.Capture.frames`` decodes with the same decoders at the same baud.

``record`` runs a live session: a reader thread per port (``tools.logger.port_readers``) sets its device
up, then one thread reads every serial port and queues every read; the capture is opened once every
device has been set up (so its metadata holds the baud each was found at) and the reads queued
meanwhile go in first; then it drains the queue (once every ``PACE`` when nothing outside waits on it),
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
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from drivers import j1939, ports, registry, speed
from drivers.frames import Frame, GpsFrame, ImuFrame, SolutionFrame
from tools.capture import CAN_DEVICE, CaptureError, drive
from tools.capture import writer as capture_writer
from tools.capture.atomic import write_atomic
from tools.capture.writer import CaptureWriter
from tools.errors import UserError
from tools.logger import fusion_setup, gps_time
from tools.logger.device_setup import SetupResult
from tools.logger.gps_time import GpsTime
from tools.logger.parts import KeepFree, Split, free_bytes
from tools.logger.port_readers import CanReader, Item, Kind, PortHub, SerialReader
from tools.logger.status import DeviceState, Status, decoder_errors

if TYPE_CHECKING:
    from tools.logger.live_view import LiveView

FLUSH_EVERY = 1.0  # s: what a crash may lose at most
STATUS_EVERY = 1.0  # s: the default between status lines
STATUS_FILE_EVERY = 1.0  # s between rewrites of the status file
JOIN_TIMEOUT = 2.0  # s a reader may take to leave its read
BATCH = 256  # queue items handled between looks at the clock
# s between looks at the queue when nothing outside waits on the loop (no --can-out, no --live): woken
# for every read (several hundred a second), the loop cost more in wake-ups than in work; once a pace it
# takes every read that came meanwhile (reads wait at most this, frames reach fusion at most this later)
PACE = 0.05
# s: the same while a live view's client is subscribed to something, whose delay to the client is
# promised (docs/live-view.md); a view nobody watches asks nothing of the loop
LIVE_PACE = 0.01
# Frames reach the navigator in the order of their first byte, as a batch run over the capture feeds
# them, not in the order they were completed: a #20 takes 40 ms on its line while IMU packets finish
# beside it. Held this long (s), a frame has been completed and read before anything stamped later goes.
# A live session goes sooner where it knows more (``Recorder.watch``): a frame goes once no port can
# still deliver one that began before it.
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


SEND_TIMEOUT = 0.005  # s a CAN output frame may wait for its adapter before it is counted as failed


class CanOut:
    """The gateway's J1939 output: each IMU-440 sample (ARI + ACCS) and each solution (VP1 + VDS)."""

    def __init__(self, spec: str) -> None:
        self.bus = ports.open_can(spec)
        # an slcan adapter answers every frame, and python-can reads its port only in recv, which an
        # output never calls: the answers are thrown away after each send, or they would fill the port
        self._answers = getattr(self.bus, "serialPortOrig", None)
        self.sent = 0
        self.failed = 0
        self.last_error = ""

    def send(self, messages: Iterable[can.Message]) -> None:
        for m in messages:
            try:
                self.bus.send(m, timeout=SEND_TIMEOUT)  # an adapter that stopped reading costs the frame
                self.sent += 1
            except (can.CanError, OSError) as e:  # a full bus or a lost adapter costs output, not the log
                self.failed += 1
                self.last_error = str(e).splitlines()[0] if str(e) else type(e).__name__
        try:
            if self._answers is not None and self._answers.in_waiting:
                self._answers.reset_input_buffer()
        except OSError:  # a lost adapter: the next send says so
            pass

    def imu(self, f: ImuFrame) -> None:
        self.send(j1939.imu_messages(f))

    def solution(self, s: SolutionFrame) -> None:
        speed = math.hypot(s.vel_enu[0], s.vel_enu[1])
        self.send(j1939.solution_messages(s.lat, s.lon, s.heading, speed, s.height, s.pitch, s.t))

    def close(self) -> None:
        try:
            self.bus.shutdown()
        except (can.CanError, OSError):  # the adapter went first (a bench that closed its end)
            pass


class Recorder:
    """The step functions from port bytes to a capture. ``bauds``: device -> line rate of its raw
    channel (the decoder spreads a read's bytes over their line time)."""

    def __init__(self, writer: CaptureWriter, bauds: Mapping[str, int], navigator: Any | None = None,
                 can_out: CanOut | None = None, speed_source: speed.SpeedSource | None = None) -> None:
        self.writer = writer
        # where the navigator's vehicle speed comes from on the bus (CCVS1 unless the rig says otherwise)
        self.speed = speed_source or speed.Ccvs1Speed()
        self.noise_told = 0  # IMU noise identifications written so far
        self._watch = getattr(navigator, "noise_watch", None)  # IMU noise identified at standstills
        self._aid = getattr(getattr(getattr(navigator, "parts", None), "corrector", None), "odometer", None)
        self._faults_told = (0, -math.inf)  # wheel speeds refused when last told, and when
        self.decoders = {d: registry.get(d).decoder(b) for d, b in bauds.items()}
        self.j1939 = j1939.Decoder()
        self.navigator = navigator
        self.can_out = can_out
        self.frames: dict[str, int] = {}
        self.solutions = 0
        self.last_fix: GpsFrame | None = None
        self.t_last = 0.0  # s: the latest frame's first byte
        # One IMU drives the INS: the IMU-440 when it is logged, else a J1939 IMU on the CAN bus. The
        # bus's other frames (another gateway's VP1, wheel speed) are logged, not fused.
        self.can_imu = "imu440" not in self.decoders
        self.gps_time = GpsTime(writer.origin_ns)  # the host clock against the receiver's UTC
        self._to_fuse: list[tuple[float, int, Frame]] = []  # heap by first-byte time
        self._n_fused = 0
        self.fusion_failed: str | None = None
        # per watched port: every frame it has still to deliver began at or after this time (s)
        self._known: dict[str, float] = {}

    def watch(self, devices: Iterable[str]) -> None:
        """Release frames to the navigator as soon as each of ``devices`` (serial ports, all that feed
        it) is known to hold nothing earlier: up to the first byte of a packet its decoder holds, else
        up to the moment its reader last found the port empty (``quiet``). ``FUSE_DELAY`` still bounds
        the wait (a silent or lost port holds nothing up longer)."""
        self._known = {d: -math.inf for d in devices}

    def quiet(self, device: str, t: float) -> None:
        """``device``'s reader found its port empty at ``t`` (s) after every read it queued before had
        gone through ``raw``: nothing it delivers later began earlier."""
        if device in self._known and not self.decoders[device].pending and t > self._known[device]:
            self._known[device] = t

    def raw(self, device: str, t: float, data: bytes, t_read: float | None = None) -> None:
        """One read of ``device``'s port, first byte at ``t`` (s), returned by the read at ``t_read``
        (s; None when unknown): the capture keeps both, and the decoder spreads the bytes no later."""
        dec = self.decoders[device]
        for f in self.writer.read(device, dec, t, data, t_read):
            self._route(f, device)
        if device in self._known and dec.pending:  # a frame may still begin at the first byte held
            held = dec.pending_since
            self._known[device] = -math.inf if held is None else held

    def can(self, t: float, msg: can.Message) -> None:
        """One CAN frame received at ``t`` (s). Its speed, as the rig's speed source reads it, goes to
        the navigator (a DBC signal's or OBD-II's is not a channel: ``/can/raw`` holds its bytes)."""
        decoded = self.writer.can_read(self.j1939, t, msg)
        for f in decoded:
            self._route(f, CAN_DEVICE)
        if self.navigator is not None:
            for f in self.speed.frames(msg, decoded):
                self._queue(f)

    def _route(self, f: Frame, source: str) -> None:
        """A decoded frame from port ``source``, already in the capture: counted, sent on, queued for
        fusion."""
        self.frames[source] = self.frames.get(source, 0) + 1
        if f.t is not None and f.t > self.t_last:
            self.t_last = f.t
        from_can = source == CAN_DEVICE
        if isinstance(f, GpsFrame) and not from_can:
            self.last_fix = f
            msg = self.gps_time.add(f)
            if msg is not None:
                self.writer.json_message(gps_time.TOPIC, f.t, msg, gps_time.SCHEMA_NAME, gps_time.SCHEMA)
        if self.can_out is not None and isinstance(f, ImuFrame) and not from_can:
            self.can_out.imu(f)
        if self.navigator is None:
            return
        # from the bus the navigator takes a J1939 IMU (when no IMU-440 is logged); the vehicle's speed
        # comes from ``can`` through the speed source (a method with the odo aid fuses it)
        if from_can and not (self.can_imu and isinstance(f, ImuFrame)):
            return
        self._queue(f)

    def _queue(self, f: Frame) -> None:
        heapq.heappush(self._to_fuse, (f.t, self._n_fused, f))
        self._n_fused += 1

    def fuse(self, now: float) -> None:
        """Step the navigator through the frames stamped before ``now - FUSE_DELAY``, or before every
        watched port is past (``watch``) when that is later, in time order. A navigator that fails is
        switched off with one line in /diagnostics: recording goes on."""
        heap = self._to_fuse
        if self.navigator is None or not heap:
            return
        due = now - FUSE_DELAY
        if self._known:
            due = max(due, min(self._known.values()))
        while self.navigator is not None and heap and heap[0][0] <= due:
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
            if self._watch is not None and len(self._watch.found) > self.noise_told:
                self._tell_noise(t)
            if self._aid is not None:
                self._tell_speed_faults(t)

    def _tell_speed_faults(self, t: float, every: float = 10.0) -> None:
        """Wheel speeds the filter refused (its gate, or zero while moving): a ``/diagnostics`` warning
        with the counts when there are new ones, at most one every ``every`` s; navigation goes on."""
        aid = self._aid
        refused = aid.rejected["kf1"] + aid.zero_while_moving
        told, when = self._faults_told
        if refused > told and t - when >= every:
            self._faults_told = (refused, t)
            self.writer.log(t, "warning", json.dumps({
                "source": self.speed.describe(), "refused": refused - told, "rejected": aid.rejected,
                "zero_while_moving": aid.zero_while_moving, "accepted": aid.accepted}),
                "fusion/odometer/faults")

    def _tell_noise(self, t: float) -> None:
        """Each IMU noise the navigator identified at a standstill: one line of ``/diagnostics`` and an
        ``imu_noise`` metadata record (its figures, JSON)."""
        for found in self._watch.found[self.noise_told:]:
            self.noise_told += 1
            figures = {"standstill": self.noise_told, **found.as_dict()}
            self.writer.log(t, "info", json.dumps(figures), "fusion/imu_noise")
            self.writer.add_metadata("imu_noise", {k: json.dumps(v) for k, v in figures.items()})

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
            aid = self._aid
            if aid is not None:
                self.writer.log(self.t_last, "info", json.dumps({
                    "source": self.speed.describe(),
                    "accepted": aid.accepted, "rejected": aid.rejected,
                    "zero_while_moving": aid.zero_while_moving,
                    "scale_factor": aid.estimator.scale_factor, "latency_s": aid.estimator.latency}),
                    "fusion/odometer")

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
    split: Split = field(default_factory=Split)  # parts NAME-YYYYmmddTHHMMSS-NNN.mcap (off by default)
    keep_free: int | None = None  # bytes to keep free by deleting this output's oldest parts
    status_every: float = 1.0  # s between status lines (a minute under systemd: the journal)
    status_file: Path | None = None  # rewritten each second with the status as one JSON line
    # speed source, IMU noise, mount (None: from the configuration file named in ``metadata["config"]``)
    fusion: fusion_setup.FusionSetup | None = None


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
    """The state of a running session on top of its Recorder: setup results, gaps, states, and the
    capture being written: one file, or (``session.split``) the current part of a run of parts."""

    def __init__(self, session: Session, results: dict[str, SetupResult | None], report: Report) -> None:
        self.session = session
        self.results = results
        self.report = report
        self.gaps: list[_Gap] = []
        self.delivery: dict[str, dict[str, Any]] = {}  # per serial port: low latency, granularity
        self._coarse_told: set[str] = set()
        self.states = {d: "ok" if r is None or r.state != "silent" else "silent" for d, r in results.items()}
        self.origin_ns = time.time_ns() - time.monotonic_ns()  # capture clock = monotonic s, log times POSIX
        self.index = 0  # of the part being written
        self.run: str | None = None  # the run's name, NAME-YYYYmmddTHHMMSS of its first part
        self.written: list[Path] = []  # parts closed so far
        self.closed_bytes = 0  # their size when closed
        self.recorder: Recorder | None = None
        self.part_started = time.monotonic()
        self.part_size = 0  # bytes of the current part at its last flush
        self.writer = self._open_writer(self.part_started)
        self.can_out: CanOut | None = None
        try:
            self.can_out = CanOut(session.can_out) if session.can_out else None
        except ports.PortError:
            self.writer.discard()
            raise
        bauds = {d: self._baud(d) for d in session.devices}
        self.recorder = Recorder(self.writer, bauds, session.navigator, self.can_out,
                                 session.fusion.speed if session.fusion is not None else None)
        self.keep_free = (KeepFree(session.output, session.keep_free, self._tell_disk)
                          if session.keep_free is not None else None)

    def _open_writer(self, t: float) -> CaptureWriter:
        """The writer of the next part (or of the one capture), opened at ``t`` on the capture clock."""
        meta = self._metadata()
        path = self.session.output
        previous = self.writer.path.name if self.index else None
        if self.session.split.on:
            path = drive.part_name(self.session.output, self.origin_ns / 1e9 + t, self.index)
            if self.run is None:
                self.run = path.name[:-len(f"-{self.index:03d}{drive.SUFFIX}")]
            carried = ({d: dec.pending for d, dec in self.recorder.decoders.items()}
                       if self.recorder is not None else {})
            meta["part"] = {"run": self.run, "index": self.index,
                            "previous": previous,
                            "split": self.session.split.as_dict(), "carried_bytes": carried}
        origin = self.writer.enu_origin if self.index else None  # one ENU frame for the run's poses
        # each part's writer gets a tap of its own from the live view (its channel ids start over)
        tap = self.session.live.tap() if self.session.live is not None else None
        w = CaptureWriter(path, meta, self.origin_ns, recoverable=True, tap=tap, enu_origin=origin)
        if self.index:
            w.log(t, "info", f"part {self.index} of {self.run}, continuing {previous}: a frame "
                  "whose bytes began there is in this part, decoded from both", "navhil")
        self.part_started = t
        self.part_size = 0
        return w

    def rotate(self, t: float) -> None:
        """End the current part and go on in a new one, between two reads: the decoders, the fusion
        and their held bytes and frames carry over, only the writer changes."""
        old = self.writer
        self.index += 1
        try:
            new = self._open_writer(t)
        except CaptureError:
            self.index -= 1
            raise
        self.writer = new
        assert self.recorder is not None
        self.recorder.writer = new
        try:
            self.written.append(self._close_writer(old, t))
            self.closed_bytes += os.path.getsize(self.written[-1])
            self.report(f"wrote {self.written[-1]}; recording goes on in {new.part}")
        except CaptureError:
            new.discard()
            self.writer = self.recorder.writer = old
            raise
        if self.keep_free is not None:
            self.keep_free.check()

    def split_due(self, now: float) -> bool:
        return self.session.split.on and self.session.split.due(self.part_started, now, self.part_size)

    def flush(self) -> None:
        self.writer.flush()
        try:
            self.part_size = os.path.getsize(self.writer.part)
        except OSError:
            pass
        if self.keep_free is not None:
            self.keep_free.check()

    def status_extra(self, now: float, started: float, state: str = "recording") -> dict[str, Any]:
        """What the status file says beside the devices: the file, sizes, free space, uptime."""
        try:
            free: int | None = free_bytes(self.session.output.parent)
            size = os.path.getsize(self.writer.path if state == "stopped" else self.writer.part)
        except OSError:
            free, size = None, 0
        return {"state": state, "time_utc": _utc_text(self.origin_ns / 1e9 + now),
                "uptime_s": round(now - started, 3),
                "file": str(self.writer.path if state == "stopped" else self.writer.part),
                "part": self.index if self.session.split.on else None, "parts_written": len(self.written),
                "file_bytes": size, "run_bytes": size + self.closed_bytes, "free_bytes": free,
                "output": str(self.session.output), "ports": self.delivery,
                "gps_time": None if self.recorder is None else self.recorder.gps_time.summary()}

    def _tell_disk(self, text: str) -> None:
        self.writer.log(time.monotonic(), "warning", text, "navhil")
        self.report(text)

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
        meta = {"source": "log", "devices": devices, **self.session.metadata,
                "clock_sync": gps_time.clock_sync()}
        if self.recorder is not None and (gps := self.recorder.gps_time.summary()) is not None:
            meta["gps_time"] = gps  # a later part: the estimate so far
        return meta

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
        elif kind is Kind.PORT:
            self.delivery[device] = payload.as_dict()
            g = payload.granularity
            if g is not None and g > ports.COARSE and device not in self._coarse_told:
                self._coarse_told.add(device)
                text = (f"{device}: the port hands bytes over every {g * 1e3:.1f} ms or so (low latency: "
                        f"{payload.low_latency}): first-byte stamps are that coarse, not 1 ms; a USB-serial "
                        "adapter's latency timer does this (set it low: setserial PORT low_latency, or "
                        "/sys/bus/usb-serial/devices/*/latency_timer)")
                self.writer.log(t, "warning", text, device)
                self.report(text)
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

    def _summary(self) -> dict[str, Any]:
        assert self.recorder is not None
        summary: dict[str, Any] = {
            "gaps": [g.as_dict() for g in self.gaps],
            "setup": {d: r.as_dict() if r is not None else None for d, r in self.results.items()},
            "decoders": self.recorder.stats(), "solutions": self.recorder.solutions,
            "ports": self.delivery, "gps_time": self.recorder.gps_time.summary()}
        if self.can_out is not None:
            summary["can_out"] = {"sent": self.can_out.sent, "failed": self.can_out.failed,
                                  "last_error": self.can_out.last_error}
        if self.keep_free is not None:
            summary["keep_free"] = {"bytes": self.keep_free.keep_free, "deleted": self.keep_free.deleted}
        return summary

    def _close_writer(self, w: CaptureWriter, t: float, last: bool = False) -> Path:
        """Write the closing ``log`` record (totals of the run so far) and finish the part."""
        summary = self._summary()
        if self.session.split.on:
            summary["part"] = {"index": self.index if last else self.index - 1, "last": last}
        w.add_metadata("log", {k: json.dumps(v) for k, v in summary.items()})
        return w.close()

    def close(self, t: float) -> Path:
        assert self.recorder is not None
        self.recorder.finish()
        if self.session.fusion is not None and self.recorder.navigator is not None:
            saved = fusion_setup.save_state(self.session.fusion, self.recorder.navigator, self.session.output)
            if saved is not None:
                self.writer.log(t, "info", saved, "fusion/mount")
                self.report(saved)
        for g in self.gaps:
            if g.t_back is None:
                self.writer.log(t, "warning", f"{g.device}: port still lost at the end", g.device)
        if self.can_out is not None:
            self.can_out.close()
        path = self._close_writer(self.writer, t, last=True)
        self.written.append(path)
        return path


Reader = SerialReader | CanReader | PortHub


def _start_readers(session: Session, out: queue.SimpleQueue, stop: threading.Event) -> list[Reader]:
    """The readers' threads, started: one thread reads every serial port once its device is set up
    (``PortHub``: one wake-up serves every port with bytes, no thread switch between ports), a thread
    per port sets it up and reopens it, and the CAN input has its own."""
    hub = PortHub(stop)
    readers: list[Reader] = [hub]
    try:
        for d, spec in session.devices.items():
            # with CAN output each read goes at once: its latency is promised; without it a read waits for
            # the rest of its message, which costs fewer wake-ups and reads. A live view reads the same
            # way as without one (at most 3.5 ms more for an IMU packet, docs/live-view.md#figures), so
            # that what is recorded does not depend on whether a view is served
            settle = session.can_out is None
            readers.append(SerialReader(d, spec.url, spec.baud, spec.rate_hz, out, stop, session.setup,
                                        settle=settle, hub=hub))
        if session.can:
            readers.append(CanReader(session.can, out, stop))
    except ports.PortError:
        for r in readers:
            r.close()
        raise
    for r in readers:
        r.start()
    return readers


def _stop(readers: list[Reader], stop: threading.Event) -> None:
    stop.set()
    for r in readers:
        if isinstance(r, PortHub):
            r.wake()
    for r in readers:  # the hub hands its ports back as it ends; each reader then closes its own
        r.join(JOIN_TIMEOUT)


def _drain(q: queue.SimpleQueue, handle: Callable[[Any], None], limit: int | None = None) -> bool:
    """Handle what ``q`` holds, at most ``limit`` items; True when it was emptied."""
    n = 0
    while limit is None or n < limit:
        try:
            item = q.get_nowait()
        except queue.Empty:
            return True
        handle(item)
        n += 1
    return False


def _utc_text(posix_s: float) -> str:
    return datetime.fromtimestamp(posix_s, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class _StatusFile:
    """The status as one JSON line in ``path``, rewritten atomically; a write that fails (the folder
    went, the disk is full) is told once and never costs the recording."""

    def __init__(self, path: Path, t0: float, report: Report) -> None:
        self.path = path
        self.status = Status(t0)
        self.report = report
        self._failed = False

    def write(self, live: _Live, now: float, started: float, state: str = "recording") -> None:
        assert live.recorder is not None
        rec = self.status.record(now, live.device_states(), live.recorder.fix_text(), live.recorder.solutions,
                                 live.status_extra(now, started, state))
        try:
            write_atomic(self.path, json.dumps(rec) + "\n")
            self._failed = False
        except (OSError, UserError) as e:
            if not self._failed:
                self._failed = True
                self.report(f"cannot write the status file {self.path}: "
                            f"{getattr(e, 'strerror', None) or e}; recording goes on")


def _configure_fusion(session: Session, report: Report) -> None:
    """The configuration file's speed source, IMU noise and mount into the session: the navigator made
    with them, the capture's metadata saying them."""
    if session.fusion is None:
        fusion = session.metadata.get("fusion") or {}
        session.fusion = fusion_setup.from_config(session.metadata.get("config"), session.output,
                                                  fusion.get("mounting"))
    setup = session.fusion
    if session.navigator is not None:
        session.navigator = fusion_setup.navigator_with(session.navigator, setup)
    meta = setup.metadata()
    if "vehicle_mount_deg" in meta:
        session.metadata["vehicle_mount_deg"] = meta.pop("vehicle_mount_deg")
    session.metadata["fusion"] = {**(session.metadata.get("fusion") or {}), **meta}
    for line in setup.notes:
        report(line)


class _Obd2Requests:
    """The OBD-II vehicle speed request on the CAN input at the rate the rig says (a car's ECU answers
    only when asked); a send that fails costs that request only."""

    def __init__(self, session: Session, readers: list[Reader]) -> None:
        hz = session.fusion.obd2_request_hz if session.fusion is not None else None
        self.reader = next((r for r in readers if isinstance(r, CanReader)), None) if hz else None
        self.every = 1.0 / hz if hz else math.inf
        self.next = time.monotonic()
        self.sent = self.failed = 0

    def send(self, now: float) -> None:
        if self.reader is None or now < self.next:
            return
        self.next = max(self.next + self.every, now)
        bus = self.reader.bus
        try:
            if bus is None:
                raise OSError("the CAN port is being reopened")
            bus.send(speed.Obd2Speed.request())
            self.sent += 1
        except (can.CanError, OSError, ValueError):
            self.failed += 1


def record(session: Session, stop: threading.Event, report: Report, status: Report | None = None) -> Path:
    """Run ``session`` until ``stop`` is set or its duration has passed; returns the capture's path.
    ``report`` gets the lines worth a user's eye (setup results, port events), ``status`` a status line
    every second. A failing write (a full disk) stops the session with CaptureError: the ``.part``
    file keeps everything up to the last flush."""
    q: queue.SimpleQueue = queue.SimpleQueue()
    _configure_fusion(session, report)  # before any port is opened: a bad [odometer] is one line
    # the capture layer's kernels loaded before any port is opened, as the navigator's are: the first
    # frames written would otherwise wait for them (seconds on a loaded machine), in the live loop
    capture_writer.warm()
    st_t0 = time.monotonic()
    st = Status(st_t0)  # the reads of the setup phase count in the first rates
    readers = _start_readers(session, q, stop)
    obd2 = _Obd2Requests(session, readers)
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
    status_file = None if session.status_file is None else _StatusFile(session.status_file, st_t0, report)
    try:
        for item in early:
            live.handle(item)
        del early
        serial_readers = [r for r in readers if isinstance(r, SerialReader)]
        if not session.can:  # a CAN input's frames (a J1939 IMU, wheel speed) keep the fixed hold
            live.recorder.watch(r.device for r in serial_readers)
        t_start = time.monotonic()
        end = math.inf if session.duration is None else t_start + session.duration
        next_flush = t_start + FLUSH_EVERY
        every = session.status_every
        next_status = t_start + every
        next_file = t_start
        fusion_reported = False
        # CAN output goes at once and the live view within LIVE_PACE while a client watches: their
        # latencies are promised
        view = session.live
        if view is not None:  # the loop's reads go to the view as one burst a wake (release below)
            view.bursts = True
        pace = 0.0 if live.can_out is not None else PACE
        while not stop.is_set():
            if pace and view is not None:
                pace = LIVE_PACE if view.watched else PACE
            now = time.monotonic()
            if now >= end:
                break
            if not pace:  # woken by each read
                try:
                    live.handle(q.get(timeout=min(0.1, max(end - now, 0.0))))
                except queue.Empty:
                    pass
            woke = time.monotonic()
            quiet = [(r.device, r.quiet) for r in serial_readers]  # what they queued by now goes next
            emptied = _drain(q, live.handle, BATCH)
            if emptied:
                for device, t_quiet in quiet:
                    live.recorder.quiet(device, t_quiet)
            now = time.monotonic()
            obd2.send(now)
            live.recorder.fuse(now)
            if live.recorder.fusion_failed and not fusion_reported:
                report(live.recorder.fusion_failed)
                fusion_reported = True
            if now >= next_flush:
                live.flush()
                next_flush = now + FLUSH_EVERY
            if live.split_due(now):
                live.rotate(now)
            if (status is not None or session.live is not None) and now >= next_status:
                size = os.path.getsize(live.writer.part) + live.closed_bytes
                states = live.device_states()
                if status is not None:
                    status(st.line(now, states, live.recorder.fix_text(), live.recorder.solutions, size))
                if session.live is not None:
                    session.live.status(now, live.writer.part, size, states, live.recorder.fix_text(),
                                        live.recorder.solutions)
                next_status += every * max(1, math.floor((now - next_status) / every) + 1)
            if status_file is not None and now >= next_file:
                status_file.write(live, now, t_start)
                next_file += STATUS_FILE_EVERY * max(1, math.floor((now - next_file) / STATUS_FILE_EVERY) + 1)
            if view is not None:
                view.release()
            # paced, the loop wakes once a pace and takes what came meanwhile; a queue it could not empty
            # is gone on with at once. time.sleep is cheaper than stop.wait (no lock made each time)
            if pace and emptied and (rest := min(pace - (time.monotonic() - woke), end - now)) > 0:
                time.sleep(rest)
        _stop(readers, stop)
        _drain(q, live.handle)
        path = live.close(time.monotonic())
        if status_file is not None:
            status_file.write(live, time.monotonic(), t_start, "stopped")
        return path
    except CaptureError as e:
        _stop(readers, stop)
        try:
            live.writer.abandon()
        except OSError:  # closing flushes once more into the full disk; the file is closed all the same
            pass
        if status_file is not None:  # a display shows that the logger stopped, and what it kept
            status_file.write(live, time.monotonic(), st_t0, "failed")
        if live.can_out is not None:
            live.can_out.close()
        raise CaptureError(f"{e}: logging stopped; {live.writer.part} keeps everything up to the last "
                           "flush (complete it with navhil recover)") from None
    except BaseException:  # anything else (a bug, a second Ctrl-C): stop reading, keep the .part
        _stop(readers, stop)
        live.writer.abandon()
        raise
