"""The Navigator: frames in (as a live logger delivers them), 20 Hz solutions out
(docs/architecture.md#data-flow).

``Navigator(method, config).step(frame)`` takes ImuFrame (100 Hz), GpsFrame (1 Hz; mode "none" / "init"
or no position = no fix), HeadingFrame (10 Hz) and, for a method with the wheel-speed aid, the J1939
decoder's CCVS1 MessageFrame (``wheel_speed``, 10 Hz) in time order and returns the SolutionFrames that became
due. ``run(method, frames, config)`` is the batch path: the same ``step`` over a whole recording, the
solutions as a ``SOLUTION_DTYPE`` array.

Pipeline per method (``MethodParts``, built from its name by ``fusion.methods``):

1. IMU stage: IMU samples -> (possibly later) samples; identity for ``kf`` / ``ukf``, a de-noiser for the
   EITF methods (which delay the IMU by 0.31 s). The INS runs at the stage's output time.
2. Alignment (``fusion.align``) at a GPS fix, static or moving, then INS + KF1 (+ KF2 / A-INS windows):
   aiding measurements wait in a queue until the INS time reaches theirs and are applied at the epoch
   that ends at or after them (GPS position brought forward by its velocity to the epoch's time, a
   compass heading by the epoch's turn rate).
3. Output: the INS solution, unless the method's ``corrector`` (the LSSVM-NARX hybrid, ``fusion.hybrid``)
   returns a corrected position from the ``EpochView`` it is shown each epoch.

KF2 / A-INS windows: while GPS is up a window restarts every ``window`` s (at a GPS update); when no fix
was accepted for ``gps_timeout`` s an outage window starts (its ``start`` is the last fix's time) and
runs until GPS returns. KF1 in an outage is aided by the compass alone (the paper's KF method).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.frames import (
    GPS_MODES,
    NO_FIX,
    SOLUTION_DTYPE,
    Frame,
    GpsFrame,
    HeadingFrame,
    ImuFrame,
    MessageFrame,
    SolutionFrame,
)
from fusion import earth
from fusion.align import AlignConfig, Aligner, Alignment
from fusion.imu_noise import Identified, StandstillNoise
from fusion.ins import IMU440_TO_BODY, EpochBuffer, Strapdown, dcm
from fusion.kf import AidingNoise, CompassWindow, ImuNoise, Kf, initial_covariance, solution

Array = NDArray[np.float64]
EPOCH_RATE = 20.0  # Hz: the INS epoch rate (the paper's 20 Hz strapdown)


class Aid(IntEnum):
    """A kind of aiding measurement waiting for the INS (at equal times GPS goes first, as before)."""

    GPS = 0
    COMPASS = 1
    SPEED = 2


WHEEL_SPEED = "CCVS1"  # the MessageFrame kind whose ``wheel_speed`` (m/s) the wheel-speed aid takes
# ... and the kinds it takes beside it: a DBC signal's or OBD-II's speed (``drivers.speed.SPEED_KIND``)
SPEED_KINDS = (WHEEL_SPEED, "vehicle-speed")


class _Aiding(NamedTuple):
    t: float  # s, when the measurement holds (a wheel speed: when it arrived)
    kind: Aid
    payload: tuple  # GPS: (fix [lat, lon, h, ve, vn, vu], sigmas); compass: (true heading,); speed: (m/s,)


class Row(NamedTuple):
    """One epoch's solution as the navigator computes it: position, ENU velocity, attitude (rad), the
    KF1 position sigmas east / north / up (m), and what aided it."""

    t: float
    lat: float
    lon: float
    height: float
    ve: float
    vn: float
    vu: float
    roll: float
    pitch: float
    heading: float
    std_e: float
    std_n: float
    std_u: float
    aiding: str


@dataclass(frozen=True)
class NavConfig:
    """Navigator settings. ``imu_rate`` (Hz) and ``epoch_samples`` (INS epoch = 5 samples: 20 Hz; for
    another IMU rate use ``at_rate``: a wrong rate integrates every sample over the wrong period);
    ``mount``: C_s^b, sensor -> body; ``declination`` (rad, east positive) for magnetic compass headings
    whose sentence carries no variation (the KVH's HDM);
    ``window``: KF2 / A-INS window (s); ``gps_timeout``: no accepted fix for this long = outage (s);
    ``gps_latency``: fix time = frame time minus this (s); ``vehicle_mount``: (pitch, yaw) rad of the
    vehicle's forward axis in body axes known before the drive, for the vehicle constraints from the
    start (``fusion.constraints.MountEstimator``; None: estimated during the drive); filter and
    alignment settings."""

    imu_rate: float = 100.0
    epoch_samples: int = 5
    mount: tuple[tuple[float, ...], ...] = tuple(map(tuple, IMU440_TO_BODY))
    declination: float = 0.0
    window: float = 45.0
    gps_timeout: float = 1.5
    gps_latency: float = 0.0
    vehicle_mount: tuple[float, float] | None = None
    imu_noise_auto: bool = False
    imu: ImuNoise = field(default_factory=ImuNoise)
    aiding: AidingNoise = field(default_factory=AidingNoise)
    align: AlignConfig = field(default_factory=AlignConfig)

    def at_rate(self, rate: float) -> NavConfig:
        """These settings for an IMU sampled at ``rate`` Hz, the INS epoch kept near 20 Hz."""
        if not rate > 0.0:
            raise ValueError(f"IMU rate must be positive, got {rate}")
        return dataclasses.replace(self, imu_rate=float(rate), epoch_samples=max(1, round(rate / EPOCH_RATE)))


def imu_rate(frames: Iterable[Frame]) -> float | None:
    """The IMU's sample rate (Hz) from its frames' times: one over the median interval between
    consecutive timed ``ImuFrame``s (lost samples and stamp jitter leave the median alone); None with
    fewer than two."""
    t = np.array([f.t for f in frames if type(f) is ImuFrame and f.t is not None])
    dt = np.diff(t)
    dt = dt[dt > 0.0]
    return float(1.0 / np.median(dt)) if len(dt) else None


class ImuStage(Protocol):
    """Turns IMU samples into samples for the INS, possibly later (a de-noiser): one at a time (``push``,
    the live path's) or as rows (``push_rows``: t, accel, gyro, a batch run's block), the same output."""

    def push(self, t: float, accel: tuple[float, float, float], gyro: tuple[float, float, float]
             ) -> Iterable[tuple[float, Array, Array]]: ...

    def push_rows(self, rows: Array) -> Array: ...

    def flush(self) -> Iterable[tuple[float, Array, Array]]: ...


@dataclass
class EpochView:
    """What a corrector sees at the end of each epoch: time ``t`` (s), the INS (after KF1's feedback),
    KF1, the KF2 / A-INS ``window`` (``window.ains.nav``, ``window.delta_p_c``, ``window.start``),
    ``gps_up`` and ``outage`` (an outage window is running), ``gps_used`` (KF1 took a fix this epoch),
    ``last_gps`` (time of the last accepted fix, s), the epoch's IMU ``samples`` (sensor axes,
    ``EpochBuffer`` layout), the wheel ``speeds`` that became due ((arrival t s, m/s) each; only for a
    method whose parts ask for them) and ``gps_fix``, the fix KF1 took this epoch as (the time it holds s,
    [lat, lon, h, ve, vn, vu] then), None when it took none."""

    t: float
    ins: Strapdown
    kf1: Kf
    window: CompassWindow
    gps_up: bool
    outage: bool
    gps_used: bool
    last_gps: float
    samples: Array
    speeds: tuple[tuple[float, float], ...] = ()
    gps_fix: tuple[float, Array] | None = None


class Corrector(Protocol):
    """Replaces the output position: returns (lat, lon, height) or None to report the INS."""

    def __call__(self, view: EpochView) -> tuple[float, float, float] | None: ...


@dataclass
class MethodParts:
    """A method: its filter class (``Kf`` interface), IMU stage and corrector (None: none); ``speeds``:
    the corrector takes the vehicle's wheel speed (``EpochView.speeds``). The KF2 / A-INS windows run
    for the corrector, their only reader: a method without one keeps their schedule (``window.start``)
    and runs no A-INS or KF2, whose open-loop filters never reach KF1, the INS or a solution."""

    filter: type[Kf]
    imu_stage: ImuStage | None = None
    corrector: Corrector | None = None
    speeds: bool = False


class Navigator:
    """The fusion flow for one method (a ``fusion.methods`` name; ValueError for an unknown one)."""

    def __init__(self, method: str = "kf", config: NavConfig = NavConfig()) -> None:
        from fusion.methods import build  # the registry builds on this module's MethodParts

        self.method = method
        self.config = config
        self.parts = build(method, config)
        self._mount = np.array(config.mount, dtype=np.float64)
        self._aligner = Aligner(config.align, self._mount, config.declination)
        self._aid: deque[_Aiding] = deque()  # in time order
        self._rows: list[Row] = []
        self.alignment: Alignment | None = None
        self.ins: Strapdown | None = None
        self.kf1: Kf | None = None
        self.window = CompassWindow()
        self.last_gps = -math.inf
        self.outage = False
        self._buffer = EpochBuffer(config.imu_rate, config.epoch_samples)
        self._last_compass = -math.inf
        self.noise_watch = StandstillNoise(config.imu_rate, config.imu) if config.imu_noise_auto else None

    # --- input ---------------------------------------------------------------------------------------

    def step(self, frame: Frame) -> list[SolutionFrame]:
        """Take one frame; returns the solutions that became due (usually none or one)."""
        self._feed(frame)
        return self._take()

    def finish(self) -> list[SolutionFrame]:
        """End of data: run what the IMU stage still holds; returns the last solutions. A standstill in
        progress is identified (``imu_noise_auto``), for the record."""
        self._flush()
        if self.noise_watch is not None and (found := self.noise_watch.finish()) is not None:
            self.set_imu_noise(found)
        return self._take()

    def _take(self) -> list[SolutionFrame]:
        if not self._rows:
            return []
        out = [SolutionFrame("navhil", self.method, r.t, r.lat, r.lon, r.height, (r.ve, r.vn, r.vu), r.roll,
                             r.pitch, r.heading, r.aiding, (r.std_e, r.std_n, r.std_u)) for r in self._rows]
        self._rows.clear()
        return out

    def _feed(self, frame: Frame) -> None:
        # the flow runs on the gateway clock: every frame it uses is timed (the logger stamps them all)
        if type(frame) is ImuFrame:
            assert frame.t is not None, "an IMU sample without a time"
            self._imu_frames((frame,))
        elif type(frame) is GpsFrame:
            if frame.mode in NO_FIX or frame.lat is None or frame.height is None or frame.vel_enu is None:
                return
            assert frame.t is not None, "a GPS fix without a time"
            aid = self.config.aiding
            sig_h = frame.hfom if aid.use_fom and frame.hfom else aid.gps_position
            sig_v = frame.vfom if aid.use_fom and frame.vfom else aid.gps_position
            sv = aid.gps_velocity
            fix = np.array([frame.lat, frame.lon, frame.height, *frame.vel_enu])
            if self.noise_watch is not None:
                found = self.noise_watch.fix(frame.t, math.hypot(frame.vel_enu[0], frame.vel_enu[1]))
                if found is not None:
                    self.set_imu_noise(found)
            self._aid.append(_Aiding(frame.t - self.config.gps_latency, Aid.GPS,
                                     (fix, np.array([sig_h, sig_h, sig_v, sv, sv, aid.gps_velocity_up]))))
        elif type(frame) is HeadingFrame:
            assert frame.t is not None, "a heading without a time"
            true = frame.heading
            if not frame.true:  # magnetic: the sentence's own deviation and variation where it has them
                true += (frame.deviation or 0.0) + (
                    self.config.declination if frame.variation is None else frame.variation)
            self._aid.append(_Aiding(frame.t, Aid.COMPASS, (true,)))
        elif type(frame) is MessageFrame and frame.kind in SPEED_KINDS and self.parts.speeds:
            speed = frame.fields.get("wheel_speed")
            if speed is None or frame.t is None or not math.isfinite(speed):
                return  # not available (the sender's error indicator): nothing to measure
            self._aid.append(_Aiding(frame.t, Aid.SPEED, (float(speed),)))

    def set_imu_noise(self, found: Identified) -> None:
        """The IMU noise identified at a standstill into the filters' process noise: KF1 and the running
        KF2 window now, and the settings every later filter (a new window's, KF1 if not yet made) takes."""
        noise = found.noise
        self.config = dataclasses.replace(self.config, imu=noise)
        for kf in (self.kf1, self.window.kf):
            if kf is not None:
                kf.noise = noise
                kf.qc = noise.qc()

    def _flush(self) -> None:
        if self.parts.imu_stage is not None:
            self._stage_out(self.parts.imu_stage.flush())

    # --- INS time -------------------------------------------------------------------------------------

    def _imu_frames(self, frames: Sequence[ImuFrame], rows: Array | None = None) -> None:
        """Consecutive timed IMU frames: the live path's one, or the batch path's run of them between two
        other frames, there with ``rows``, their ``_imu_rows`` already made."""
        if self.noise_watch is not None:
            for f in frames:
                self.noise_watch.imu(f.t, f.accel, f.gyro)  # type: ignore[arg-type]
        stage = self.parts.imu_stage
        if stage is None:
            self._samples(_imu_rows(frames) if rows is None else rows)
            return
        if rows is not None:  # the batch path's run between two other frames: one block
            out = stage.push_rows(rows)
            if len(out):
                self._samples(out)
            return
        for f in frames:
            self._stage_out(stage.push(f.t, f.accel, f.gyro))  # type: ignore[arg-type]

    def _stage_out(self, out: Iterable[tuple[float, Array, Array]]) -> None:
        """What the IMU stage returned (time, accel, gyro each), into the INS."""
        rows = [(t, *a, *g) for t, a, g in out]
        if rows:
            self._samples(np.array(rows, dtype=np.float64))

    def _samples(self, rows: Array) -> None:
        """IMU samples (rows t s, accel, gyro; sensor axes) for the INS: before it runs, one by one into
        the alignment; then into the epoch buffer, and each epoch they complete runs (ending at its
        newest sample)."""
        i = 0
        while self.ins is None:
            if i == len(rows):
                return
            row = rows[i]
            self._align(float(row[0]), row[1:4], row[4:7])
            i += 1
        for t, samples in self._buffer.add_rows(rows[i:] if i else rows):
            self._epoch(t, samples)

    def _align(self, t: float, accel: ArrayLike, gyro: ArrayLike) -> None:
        self._aligner.add_imu(t, accel, gyro)
        while self._aid and self._aid[0].t <= t:
            ta, kind, payload = self._aid.popleft()
            if kind is Aid.COMPASS:
                self._aligner.add_heading(ta, payload[0], True)
                continue
            if kind is Aid.SPEED:
                continue  # before the INS runs there is nothing for a speed to aid
            fix = _forward(payload[0], t - ta)
            result = self._aligner.align(fix[0], fix[1], fix[2], fix[3:6])
            if result is not None:
                self._start(t, accel, gyro, result)
                return

    def _start(self, t: float, accel: ArrayLike, gyro: ArrayLike, a: Alignment) -> None:
        cfg = self.config
        self.alignment = a
        self._buffer.add(t, accel, gyro)
        self.ins = Strapdown(a.nav, self._buffer.first, self._mount)
        p0 = initial_covariance(a.nav[0], a.nav[2], a.pos_std, a.vel_std, a.att_std, cfg.imu)
        if a.gyro_bias_std is not None:
            p0[12:15, 12:15] = np.eye(3) * a.gyro_bias_std**2
        self.kf1 = self.parts.filter(p0, cfg.imu, cfg.aiding)
        self.last_gps = t
        self._restart(t)

    def _epoch(self, t: float, samples: Array) -> None:
        cfg = self.config
        ins, kf1, window = self.ins, self.kf1, self.window
        # an epoch comes only after _start: it set the INS and KF1 and began the window
        assert ins is not None and kf1 is not None and window.start is not None
        if window.active:
            window.propagate_beside(kf1, ins, samples)
        else:
            kf1.propagate(ins, samples)
        aiding = "none"
        gps_used = False
        speeds: list[tuple[float, float]] = []
        gps_fix: tuple[float, Array] | None = None
        while self._aid and self._aid[0].t <= t:
            ta, kind, payload = self._aid.popleft()
            if kind is Aid.SPEED:
                speeds.append((ta, payload[0]))
            elif kind is Aid.GPS:
                if kf1.update_gps(ins.nav, _forward(payload[0], t - ta), payload[1]):
                    ins.correct(kf1.x)
                    kf1.reset()
                    gps_used = True
                    gps_fix = (ta, payload[0])
                    aiding = "gps"
                    self.last_gps = t
            elif t - self._last_compass >= cfg.aiding.compass_interval - 1e-6:
                self._last_compass = t
                heading = payload[0] if t == ta else self._heading_forward(payload[0], t - ta, samples)
                if kf1.update_heading(ins.nav, heading):
                    ins.correct(kf1.x)
                    kf1.reset()
                    if aiding == "none":
                        aiding = "compass"
                if window.active:
                    window.update_heading(heading)
        if gps_used:
            if self.outage or t - window.start >= cfg.window - 1e-6:
                self.outage = False
                self._restart(t)
        elif not self.outage and t - self.last_gps > cfg.gps_timeout:
            self.outage = True
            self._restart(self.last_gps)
        corrector = self.parts.corrector
        fixed = None
        if corrector is not None:  # it may also correct the INS (the hybrid's vehicle constraints)
            view = EpochView(t, ins, kf1, window, t - self.last_gps <= cfg.gps_timeout, self.outage, gps_used,
                             self.last_gps, samples, tuple(speeds), gps_fix)
            fixed = corrector(view)
        nav = ins.nav  # read after the corrector, so the row is one state: position, velocity and attitude
        lat, lon, h = nav[0], nav[1], nav[2]
        if fixed is not None:
            lat, lon, h = fixed
            aiding = "predicted"
        self._rows.append(Row(t, lat, lon, h, *solution(nav, kf1.p, lat, h), aiding))

    def _restart(self, t: float) -> None:
        """A KF2 / A-INS window begins at ``t`` (s): from the INS and KF1 when a corrector reads it, else
        only its start (``MethodParts``)."""
        if self.parts.corrector is None:
            self.window.start = t
        else:
            assert self.ins is not None and self.kf1 is not None, "a window starts from the running INS"
            self.window.restart(self.ins, self.kf1, t)

    def _heading_forward(self, heading: float, dt: float, samples: Array) -> float:
        """A compass heading (rad) brought ``dt`` s forward at the epoch's turn rate: heading (clockwise)
        changes at minus the rate about the local vertical."""
        ins = self.ins
        assert ins is not None, "headings are brought forward in epochs, after the INS started"
        w_n = dcm(ins.nav) @ (self._mount @ samples[:, 4:7].mean(axis=0) - ins.nav[13:16])
        return heading - w_n[2] * dt


def _imu_rows(frames: Sequence[ImuFrame]) -> Array:
    """IMU frames as rows t (s), accel, gyro (sensor axes): float64[n, 7]."""
    return np.array([(f.t, *f.accel, *f.gyro) for f in frames], dtype=np.float64)


def _forward(fix: Array, dt: float) -> Array:
    """A fix (lat, lon, h, ve, vn, vu) moved ``dt`` s along its own velocity."""
    if dt == 0.0:
        return fix
    rm, rn = earth.radii(fix[0])
    out = fix.copy()
    out[0] += fix[4] * dt / (rm + fix[2])
    out[1] += fix[3] * dt / ((rn + fix[2]) * math.cos(fix[0]))
    out[2] += fix[5] * dt
    return out


def run(method: str, frames: Iterable[Frame], config: NavConfig = NavConfig()) -> np.ndarray:
    """The batch path: ``Navigator.step`` over every frame, then ``finish``; solutions as SOLUTION_DTYPE."""
    nav = Navigator(method, config)
    rows = []
    imu: list[ImuFrame] = []  # the IMU frames since the last other frame, handed over as one run
    for frame in frames:
        if type(frame) is ImuFrame:
            imu.append(frame)
            continue
        if imu:
            nav._imu_frames(imu, _imu_rows(imu))
            imu = []
        nav._feed(frame)  # step without building SolutionFrames: the rows are the same
        if nav._rows:
            rows.extend(nav._rows)
            nav._rows.clear()
    if imu:
        nav._imu_frames(imu, _imu_rows(imu))
    nav._flush()
    rows.extend(nav._rows)
    out = np.zeros(len(rows), SOLUTION_DTYPE)
    if rows:
        a = np.array([r[:-1] for r in rows], dtype=np.float64)  # every field but aiding
        out["t"], out["lat"], out["lon"], out["height"] = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
        out["vel_enu"] = a[:, 4:7]
        out["roll"], out["pitch"], out["heading"] = a[:, 7], a[:, 8], a[:, 9]
        out["pos_std_enu"] = a[:, 10:13]
    return out


def rest_frames(rate: float = 100.0, seconds: float = 3.0) -> Iterator[Frame]:
    """A unit at rest, level, with a fix and a heading: enough to align and run every stage once, the
    IMU at ``rate`` Hz. The samples carry a little white noise, as any sensor's do (a de-noiser has no
    Hurst exponent for a constant signal)."""
    g = 9.80665
    rng = np.random.default_rng(0)
    n_imu = int(seconds * rate)
    noise = rng.normal(0.0, 1.0, (n_imu, 6)) * [0.01, 0.01, 0.01, 1e-3, 1e-3, 1e-3]
    heading_every, fix_every = max(1, round(rate / 10.0)), max(1, round(rate))
    for k, n in enumerate(noise.tolist()):
        t = k / rate
        yield ImuFrame("imu440", "S1", t, (n[0], n[1], n[2] - g), (n[3], n[4], n[5]))
        if k % heading_every == 0:
            yield HeadingFrame("kvh", "HDM", t, 0.5)
        if k % fix_every == 0:
            yield GpsFrame("superstar2", "ss2-20", t, lat=0.55, lon=2.07, height=15.0,
                           vel_enu=(0.0, 0.0, 0.0), hfom=3.0, vfom=5.0, sats=8, mode="3d")


def warm(method: str = "kf", config: NavConfig = NavConfig()) -> None:
    """Load every numba kernel ``method`` runs, compiling it into numba's cache the first time on a
    machine: a ``Navigator`` of ``method`` over ``rest_frames`` at the configured IMU rate, so that no
    compile or cache load lands in a live loop. The one warm-up: the logger runs it before it opens a
    port, the install step to fill the cache. The learners' fits do not come in three seconds at rest;
    ``fusion.hybrid.Hybrid`` loads their kernels when it is made. Raises what the method raises on such
    a run (ValueError for an unknown method)."""
    navigator = Navigator(method, config)
    for f in rest_frames(config.imu_rate):
        navigator.step(f)
    navigator.finish()


def frames_from_arrays(imu: np.ndarray, gps: np.ndarray | None = None, heading: np.ndarray | None = None,
                       device: str = "sim") -> Iterator[Frame]:
    """Frames of batch arrays (``drivers.frames`` IMU_DTYPE, GPS_DTYPE, HEADING_DTYPE), merged in time
    order as a logger would deliver them (at equal times aiding first). NaN GPS rows are no-fix frames."""
    imu_kind = len(Aid)  # after the aiding kinds: at equal times aiding goes first
    events: list[tuple[float, int, int]] = []
    for kind, arr in ((imu_kind, imu), (Aid.GPS, gps), (Aid.COMPASS, heading)):
        if arr is not None:
            events.extend((float(t), kind, i) for i, t in enumerate(arr["t"]))
    events.sort()
    accel, gyro = imu["accel"].tolist(), imu["gyro"].tolist()
    for t, kind, i in events:
        if kind == imu_kind:
            yield ImuFrame(device, "S1", t, tuple(accel[i]), tuple(gyro[i]), seq=int(imu["seq"][i]))
        elif kind == Aid.GPS:
            assert gps is not None  # its events are there only with its array
            r = gps[i]
            if np.isnan(r["lat"]):
                yield GpsFrame(device, "fix", t, mode="none")
            else:
                ve, vn, vu = map(float, r["vel_enu"])
                yield GpsFrame(device, "fix", t, float(r["lat"]), float(r["lon"]), float(r["height"]),
                               (ve, vn, vu), hfom=_num(r["hfom"]), vfom=_num(r["vfom"]),
                               mode=GPS_MODES[int(r["mode"])])
        else:
            assert heading is not None  # its events are there only with its array
            true = bool(heading["true"][i])
            yield HeadingFrame(device, "HDT" if true else "HDM", t, float(heading["heading"][i]), true)


def _num(v: float) -> float | None:
    return None if np.isnan(v) else float(v)
