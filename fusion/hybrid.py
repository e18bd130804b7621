"""The LSSVM-NARX/KF hybrid (the paper's section 2, Fig. 1, and section 5) as navigator methods.

The navigator runs the INS with KF1 (closed loop, GPS + compass) and the KF2 / A-INS window
(``fusion.kf.CompassWindow``: restarted every 45 s while GPS is up, and at the start of an outage;
open loop, compass alone). ``Hybrid`` is the method's corrector: it sees every epoch and, at 1 Hz,

- update mode (GPS up, a 45 s window running): computes the learning target
  delta P_E = (A-INS position - GPS-corrected INS position) - delta P_C  (m),
  delta P_C being KF2's estimate of the A-INS position error, expressed in the window's axes (along and
  left of the vehicle's heading at the window's start, and up: ``to_window``; the paper's east, north,
  up with ``HybridConfig(frame="enu")``), and builds the NARX row g(t) of eq. (21)
  (``fusion.narx.NarxTDL``: the last q = 5 delta P_E and u(t)...u(t-5), u = 1 Hz means of the body-axis
  accelerations and rates as the INS integrated them, and the time since the window began). When a
  window ends its rows join the training set (the ``keep`` most recent windows) and the model is
  retrained: once per 45 s, far from the 1 Hz budget (``benchmarks/hybrid_speed.py``).
- prediction mode (an outage window running): predicts delta P_E at 1 Hz with the predictions fed back
  into the delay line, and reports the A-INS position corrected open loop by KF2's estimate plus the
  prediction (linearly extrapolated from the last two 1 Hz predictions to each 20 Hz epoch).

The model: at each retrain every candidate setting (``CANDIDATES``: r and bandwidth of the LSSVM, the
ridge of the RBF network) is scored by its recursive prediction of each held-out window (``select``);
the best is trained on all windows. Unless it beats predicting nothing by the ``guard`` margin, the hybrid
predicts nothing and reports KF1's INS (the KF method's solution); ``guard=None`` always predicts, as the
paper does.

``Schedule`` is the bookkeeping as a small state machine: which window runs, its 1 Hz ticks, and whether
its rows may train the model (a window that began less than ``settle`` s after alignment or after an
outage starts from a KF1 still converging; the rows of a window cut by an outage count up to the last
fix). Hand-over: at an outage the corrected output starts from the INS itself (the window restarts from
it with delta P_C = 0 and a prediction at tau <= 1.5 s that the model learned to be near zero); when GPS
returns the navigator's KF1 takes its first fix and the output is KF1's INS again.

With ``HybridConfig.constraints`` the land vehicle's non-holonomic constraint and zero-velocity updates
(``fusion.constraints``) aid KF1 (fed back) and KF2 (open loop) in both modes; the NHC holds in the
vehicle's axes, which ``MountEstimator`` finds from the GPS-aided velocity (epochs with a fix) before
the NHC is first applied. With ``HybridConfig.odometer`` the vehicle's wheel speed (``fusion.odometer``)
aids both filters the same way, along the vehicle's forward axis.

``method_parts`` builds every composed method (``fusion.methods``) that has a de-noiser, a learner or an
aid: the paper's ``rbf-kf``, ``lssvm-narx-kf``, ``wavelet-lssvm-narx-kf`` and ``eitf-lssvm-narx-kf``, and
the ``-nhc`` and ``eitf-ay-`` forms beyond it.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusion import earth, lssvm
from fusion.constraints import ConstraintNoise, Constraints, MountEstimator, StopDetector
from fusion.imu_stage import DenoisingStage, tilt_gyros
from fusion.ins import attitude
from fusion.kf import state_per_metre
from fusion.lssvm import Prepared
from fusion.methods import IMU_STAGES, Method, parse
from fusion.narx import NarxLayout, NarxTDL, Predictor, Regressor, SecondMean, regressor
from fusion.navigator import EpochView, MethodParts, NavConfig
from fusion.odometer import OdometerNoise, WheelSpeedAid

Array = NDArray[np.float64]
DT = 1.0  # s between the hybrid's rows: the paper's 1 Hz LSSVM-NARX/KF module
SETTLE = 30.0  # s after alignment or an outage before a window's rows may train the model
KEEP = 4  # windows in the training set
MIN_ROWS = 10  # a window cut short by an outage trains the model if it has this many rows
# A model must predict held-out windows with under this share of predicting nothing's error. At 0.7,
# models that passed by chance on three or four windows cost suburban 2.7 m with the constraints
# (11.9 against 9.2 m); at 0.5 the learner is used less and the three drives' means are lower.
GUARD = 0.5
MIN_WINDOWS = 3  # windows in the training set before a guarded model may be used
TOL = 1e-6  # s: epoch times are sums of 10 ms periods
_STARTED = "the navigator begins the KF2 / A-INS window before its first epoch"
FRAMES = ("enu", "window")


@dataclass(frozen=True)
class Begin:
    """A window began at ``start`` (s): an ``outage`` window or a 45 s update window; ``trusted``:
    its rows may train the model."""

    outage: bool
    start: float
    trusted: bool


@dataclass(frozen=True)
class End:
    """The window that began at ``start`` ended."""

    outage: bool
    start: float


@dataclass(frozen=True)
class Tick:
    """The 1 Hz row ``k`` of the current window, at ``tau`` = k dt s since it began."""

    k: int
    tau: float


Event = Begin | End | Tick


class Schedule:
    """Window bookkeeping: fed each epoch's time and the navigator's window (start, outage), returns
    what happened in order: End of the old window, Begin of a new one, then its due Ticks.

    Ticks fall at start + k dt. An outage window's start is the last fix, which lies before the epoch at
    which the outage is detected: the ticks it missed come at once (the caller then uses the latest
    IMU mean for them). A window is trusted when it is an update window that began ``settle`` s or more
    after the first window (alignment) and after the last outage ended.
    """

    def __init__(self, settle: float = SETTLE, dt: float = DT) -> None:
        self.settle = settle
        self.dt = dt
        self.start: float | None = None
        self.outage = False
        self.next_k = 0
        self._calm_since = -math.inf  # when the filter last began converging
        self._due = -math.inf  # s: from this epoch time on the next tick is due (the loop's own test)

    def epoch(self, t: float, start: float, outage: bool) -> list[Event]:
        """Events at epoch time ``t`` (s) with the window that began at ``start`` (s) running."""
        if t < self._due and start == self.start and outage == self.outage:
            return []  # most epochs: the same window, no tick due
        events: list[Event] = []
        if start != self.start or outage != self.outage:
            if self.start is None:
                self._calm_since = start
            else:
                events.append(End(self.outage, self.start))
                if self.outage and not outage:
                    self._calm_since = start
            trusted = not outage and start - self._calm_since >= self.settle - TOL
            events.append(Begin(outage, start, trusted))
            self.start, self.outage, self.next_k = start, outage, 0
        while t >= self.start + self.next_k * self.dt - TOL:
            events.append(Tick(self.next_k, self.next_k * self.dt))
            self.next_k += 1
        self._due = self.start + self.next_k * self.dt - TOL
        return events


class TrainingSet:
    """The NARX training rows of the ``keep`` most recent windows: g(t) (n, d) and delta P_E (n, 3).

    It also keeps what ``select`` made of sets of these windows (``fitted``): their rows as the learner
    takes them and the candidates fitted on them. When a window ends, the set held out for it at the
    next retrain (the other windows) is the set a candidate was fitted on for the oldest window at the
    last retrain, and those fits are the same numbers made again."""

    def __init__(self, keep: int = KEEP) -> None:
        if keep < 1:
            raise ValueError(f"keep at least one window, got {keep}")
        self.windows: deque[tuple[Array, Array]] = deque(maxlen=keep)
        self.ids: deque[int] = deque(maxlen=keep)  # each window's number in the order added
        self.added = 0  # windows ever added
        self._fitted: dict[tuple[int, ...], _Fitted] = {}

    def add(self, x: Array, y: Array) -> None:
        """Add one window's rows (the oldest window drops out when ``keep`` are held)."""
        if x.ndim != 2 or y.shape != (x.shape[0], 3) or x.shape[0] == 0:
            raise ValueError(f"expected rows (n, d) and targets (n, 3); got {x.shape}, {y.shape}")
        self.windows.append((x, y))
        self.ids.append(self.added)
        self.added += 1
        held = set(self.ids)  # what was made of a window that dropped out is never asked for again
        self._fitted = {k: v for k, v in self._fitted.items() if held.issuperset(k)}

    def fitted(self, learner: str, ids: tuple[int, ...]) -> _Fitted:
        """What is made of the windows numbered ``ids`` (held, in order) for ``learner``: made once."""
        got = self._fitted.get(ids)
        if got is None or got.learner != learner:
            pos = [self.ids.index(i) for i in ids]
            got = self._fitted[ids] = _Fitted(learner, _rows(learner, [self.windows[k] for k in pos]))
        return got

    @property
    def rows(self) -> int:
        return sum(x.shape[0] for x, _ in self.windows)

    def arrays(self) -> tuple[Array, Array]:
        """All rows, oldest window first."""
        return np.vstack([x for x, _ in self.windows]), np.vstack([y for _, y in self.windows])


# Candidate settings of each learner, chosen between by their recursive prediction of held-out windows.
# LSSVM: r of eq. (23) and the bandwidth s in standardised units, as multiples of sqrt(57) (the NARX
# width at p = q = 5: two rows lie about sqrt(2 d) apart). RBF: the ridge on the output weights.
CANDIDATES: dict[str, tuple[dict[str, Any], ...]] = {
    "lssvm": tuple({"r": r, "bandwidth": f * math.sqrt(57.0)} for r in (0.1, 1.0, 10.0, 100.0)
                   for f in (1.0, 3.0, 10.0)),
    "rbf": tuple({"ridge": ridge} for ridge in (1e-6, 1e-4, 1e-2, 1.0)),
}


@dataclass(frozen=True)
class HybridConfig:
    """The hybrid's settings: the learner (``fusion.narx.regressor`` name) and its candidate settings
    (default ``CANDIDATES[regressor]``), the NARX layout, how many windows to train on (``keep``),
    ``min_rows`` of a window cut by an outage, ``settle`` (s), the vehicle constraints and the wheel-speed
    aid (``odometer``) (None: none), and
    ``guard``: predict nothing unless the best candidate's error on held-out windows is under this share
    of predicting nothing's (``select``); None always predicts with the best candidate, as the paper.
    ``frame``: the axes delta P_E is learned in: "enu" (the paper's) or "window" (along, left, up of the
    vehicle's heading at the window's start: ``to_window``)."""

    regressor: str = "lssvm"
    candidates: tuple[dict[str, Any], ...] | None = None
    layout: NarxLayout = field(default_factory=NarxLayout)
    keep: int = KEEP
    min_rows: int = MIN_ROWS
    settle: float = SETTLE
    constraints: ConstraintNoise | None = None
    odometer: OdometerNoise | None = None
    guard: float | None = GUARD
    frame: str = "window"

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ValueError(f"frame must be one of {', '.join(FRAMES)}; got {self.frame!r}")


def free_run(model: Predictor, x: Array, q: int) -> Array:
    """Prediction mode over one window's rows ``x`` (n, d): the inner inputs (the first 3 q columns, zero
    before the start) replaced by the model's own earlier outputs, as in an outage. (n, 3) m."""
    g = x.copy()
    y = np.zeros((x.shape[0], 3))
    for k in range(x.shape[0]):
        lags = min(k, q)
        g[k, : 3 * lags] = y[k - lags : k][::-1].reshape(-1)  # y[k - 1], y[k - 2], ... y[k - lags]
        g[k, 3 * lags : 3 * q] = 0.0
        y[k] = model.predict(g[k])
    return y


class Bounded:
    """A model whose predictions are clipped, axis by axis, to the largest |delta P_E| of its training
    windows (m): in an outage the recursion feeds the model its own outputs, and a model that drifts out
    of what it learned from would otherwise run away (on the real drive, to 190 m RMS in a 45 s outage
    after two windows of training)."""

    def __init__(self, model: Regressor, bound: Array) -> None:
        self.model = model
        self.bound = bound
        self._low = -bound  # made once: predict runs for every row of every held-out window at a retrain

    def predict(self, g: Array) -> Array:
        y = np.asarray(self.model.predict(g), dtype=np.float64).reshape(3)
        return y.clip(self._low, self.bound)  # what np.clip runs, without its dispatch: a third of the time

    def free_run(self, x: Array, q: int) -> Array:
        """``free_run`` of this model over one window's rows ``x``: compiled when the model is one kernel
        expansion (``fusion.lssvm.Expansion``), row by row otherwise; the same numbers either way. The
        held-out windows of a retrain are predicted so, a dozen candidates times four windows."""
        get = getattr(self.model, "expansion", None)
        e = get() if get is not None else None
        if e is None:
            return free_run(self, x, q)
        return lssvm.free_run(e, x, q, self._low, self.bound)


def _rows(learner: str, windows: list[tuple[Array, Array]]) -> tuple[Any, Array, Array]:
    """The training rows of ``windows`` as the learner's fit takes them (the LSSVM's ``Prepared``, shared
    by the fits of every candidate), their targets, and the bound of those targets."""
    x = np.vstack([w[0] for w in windows])
    y = np.vstack([w[1] for w in windows])
    return (Prepared(x) if learner == "lssvm" else x), y, np.abs(y).max(axis=0)


def _bounded_fit(learner: str, opts: dict[str, Any], rows: tuple[Any, Array, Array]) -> Bounded:
    x, y, bound = rows
    return Bounded(regressor(learner, **opts).fit(x, y), bound)


class _Fitted:
    """A set of training windows as ``select`` uses it: its rows for ``learner`` (``_rows``) and the
    candidates fitted on them, each made when first asked for (``model``). A fit is deterministic (the
    RBF network's k-means has a fixed seed), so a model kept is the model a new fit would give."""

    def __init__(self, learner: str, rows: tuple[Any, Array, Array]) -> None:
        self.learner = learner
        self.rows = rows
        self._models: dict[tuple[tuple[str, Any], ...], Bounded] = {}

    def model(self, opts: dict[str, Any]) -> Bounded:
        key = tuple(sorted(opts.items()))
        m = self._models.get(key)
        if m is None:
            m = self._models[key] = _bounded_fit(self.learner, opts, self.rows)
        return m


def select(training: TrainingSet, learner: str, candidates: tuple[dict[str, Any], ...], q: int,
           guard: float | None = GUARD) -> tuple[Bounded | None, dict[str, Any] | None]:
    """The model to predict with: the candidate whose recursive prediction of each held-out window
    (leave one window out) has the least horizontal squared error, trained on all windows and bounded
    (``Bounded``); None when that error is not under ``guard`` times the error of predicting nothing
    (delta P_E = 0: the plain KF2 correction), or when there are fewer than ``MIN_WINDOWS`` windows.
    ``guard`` None: always the best candidate (from two windows on).

    The margin pays for the choice itself: the best of a dozen candidates scored on three or four
    windows looks better on them than it will do in the next outage; with two windows, each scored by
    a model of the other alone, the score says too little to trust.

    One-step-ahead cross-validation (true past delta P_E as inner inputs) rewards a model that just
    extrapolates its inner inputs; in an outage those inputs are its own outputs, started from zero, and
    such a model drifts away. Scoring the recursion, bounded as it will run, scores the model as it will
    be used.
    """
    windows = list(training.windows)
    if len(windows) < (2 if guard is None else MIN_WINDOWS) or (guard is not None and guard <= 0.0):
        return None, None  # a guard of 0 or less passes no model: no squared error is under it
    best = math.inf if guard is None else guard * sum(float(np.sum(y[:, :2] ** 2)) for _, y in windows)
    best_opts = None
    ids = tuple(training.ids)
    for opts in candidates:
        sse = 0.0
        for i, (xw, yw) in enumerate(windows):
            # the other windows' rows and fits, made when first needed, or kept from the last retrain
            m = training.fitted(learner, ids[:i] + ids[i + 1 :]).model(opts)
            sse += float(np.sum((m.free_run(xw, q) - yw)[:, :2] ** 2))
            if sse >= best:
                break
        if sse < best:
            best, best_opts = sse, opts
    if best_opts is None:
        return None, None
    return training.fitted(learner, ids).model(best_opts), best_opts


def delta_p_e(view: EpochView) -> Array:
    """The learning target (m, east north up): A-INS minus INS position, minus KF2's delta P_C."""
    assert view.window.ains is not None, _STARTED
    a, i = view.window.ains.nav, view.ins.nav
    rm, rn = earth.radii(i[0])
    diff = np.array([(a[1] - i[1]) * (rn + i[2]) * math.cos(i[0]), (a[0] - i[0]) * (rm + i[2]), a[2] - i[2]])
    return diff - view.window.delta_p_c_enu


def to_window(y: Array, heading: float) -> Array:
    """ENU metres (..., 3) into the window's axes: along and left of ``heading`` (rad, clockwise from
    north) and up.

    Why: what KF2 cannot see is mostly a residual of the sensors' errors (bias, scale factor, tilt left by
    KF1), fixed in the vehicle's axes. In east-north it points wherever the vehicle happened to head in
    each window, which the body-frame inputs cannot tell; along and left of the heading at the window's
    start it keeps its direction from window to window, so a model can learn it.
    """
    s, c = math.sin(heading), math.cos(heading)
    out = np.array(y, dtype=np.float64, copy=True)
    out[..., 0] = y[..., 0] * s + y[..., 1] * c
    out[..., 1] = -y[..., 0] * c + y[..., 1] * s
    return out


def from_window(y: Array, heading: float) -> Array:
    """``to_window``'s inverse: along, left, up of ``heading`` back to ENU metres."""
    out = np.array(y, dtype=np.float64, copy=True)
    out[..., 0], out[..., 1] = _turned_back(y[..., 0], y[..., 1], math.sin(heading), math.cos(heading))
    return out


def _turned_back(along: Any, left: Any, sin: float, cos: float) -> tuple[Any, Any]:
    """East and north of ``along`` and ``left`` (metres, numbers or arrays alike) of a heading with this
    sine and cosine: ``from_window``'s turn."""
    return along * sin - left * cos, along * cos + left * sin


class Hybrid:
    """The LSSVM-NARX/KF corrector (``fusion.navigator.Corrector``): module docstring.

    ``mount``: C_s^b of the IMU (the navigator's), to give the NARX body-axis means. After a run:
    ``training`` (the rows held), ``fits`` (retrains), ``picks`` (retrains that chose a model), ``model``
    (the latest, or None) and ``chosen`` (its candidate settings).
    """

    def __init__(self, config: HybridConfig, mount: Array, nav: NavConfig | None = None) -> None:
        self.config = config
        self.mount = np.asarray(mount, dtype=np.float64)
        self.schedule = Schedule(config.settle)
        self.training = TrainingSet(config.keep)
        self.tdl = NarxTDL(config.layout)
        self.model: Bounded | None = None
        self.chosen: dict[str, Any] | None = None  # the candidate settings of ``model``
        self.fits = 0
        self.picks = 0  # retrains that chose a model over predicting nothing
        self._candidates = config.candidates or CANDIDATES[config.regressor]
        # the learner's numba kernels load (or compile, once per machine) now, not at the first window end:
        # fusion.navigator.warm, the logger's warm-up at rest, reaches no fit
        warm = np.linspace(0.0, 1.0, 8 * config.layout.width).reshape(8, -1)
        if self._candidates:
            model = regressor(config.regressor, **self._candidates[0]).fit(warm, warm[:, :3])
            Bounded(model, np.ones(3)).free_run(warm, config.layout.q)
            model.predict(warm[0])
        self._mean = SecondMean(mount=self.mount)  # the epochs' samples, in body axes at each take
        self._u = np.zeros(6)  # the latest 1 Hz IMU mean
        self._rows: list[tuple[float, Array, Array]] = []  # (tick time, g, delta P_E) of this window
        self._trusted = False
        self._heading = 0.0  # rad: the vehicle's heading at the window's start (``HybridConfig.frame``)
        self._sin_cos = 0.0, 1.0  # its sine and cosine
        self._pred: deque[tuple[float, Array]] = deque(maxlen=2)  # (tau, predicted delta P_E)
        self.constraints: tuple[Constraints, Constraints] | None = None  # for KF1 and KF2
        self.odometer: WheelSpeedAid | None = None
        nav = nav or NavConfig()
        if config.constraints is not None or config.odometer is not None:
            self.mount_fit = MountEstimator(prior=nav.vehicle_mount)
        if config.constraints is not None:
            self.stops = StopDetector(nav.imu, nav.imu_rate)
            self.constraints = (Constraints(config.constraints), Constraints(config.constraints))
        if config.odometer is not None:
            self.odometer = WheelSpeedAid(config.odometer)

    def __call__(self, view: EpochView) -> tuple[float, float, float] | None:
        self._mean.add_rows(view.samples[:, 1:7])
        if self.constraints is not None:
            self._constrain(view)
        if self.odometer is not None:
            self._wheel_speed(view)
        window = view.window
        assert window.ains is not None and window.start is not None, _STARTED
        for ev in self.schedule.epoch(view.t, window.start, view.outage):
            if isinstance(ev, Tick):
                self._tick(view, ev)
            elif isinstance(ev, Begin):
                self.tdl.start()
                self._rows = []
                self._pred.clear()
                self._trusted = ev.trusted
                self._heading = attitude(window.ains.nav)[2]
                self._sin_cos = math.sin(self._heading), math.cos(self._heading)
            elif not ev.outage:
                self._commit(view.last_gps)
        if not view.outage or not self._pred:
            return None
        return self._corrected(view)

    def _constrain(self, view: EpochView) -> None:
        assert self.constraints is not None  # called only with constraints
        kf1_rules, kf2_rules = self.constraints
        self.stops.add(view.samples)
        if view.gps_used:
            self.mount_fit.add(view.ins.nav)
        # no NHC before the mount is known: a wrong one would be forced into the INS attitude, and the
        # estimate, made from that attitude, would never see the misalignment again
        r = self.mount_fit.body_to_vehicle
        kf1_rules.apply(view.kf1, view.ins.nav, view.t, self.stops.still(view.ins.nav), r, r is not None)
        view.ins.correct(view.kf1.x)
        view.kf1.reset()
        w = view.window
        assert w.kf is not None and w.ains is not None, _STARTED
        kf2_rules.apply(w.kf, w.ains.nav, view.t, self.stops.still(w.ains.nav), r, r is not None)

    def _wheel_speed(self, view: EpochView) -> None:
        assert self.odometer is not None  # called only with the wheel-speed aid
        if self.constraints is None and view.gps_used:
            self.mount_fit.add(view.ins.nav)  # with the constraints, _constrain has added it

        def feed_back() -> None:
            view.ins.correct(view.kf1.x)
            view.kf1.reset()

        w = view.window
        self.odometer.epoch(view.t, view.ins.nav, view.kf1, None if w.ains is None else w.ains.nav, w.kf,
                            w.start, view.speeds, view.gps_fix, self.mount_fit.body_to_vehicle, feed_back)

    def _tick(self, view: EpochView, tick: Tick) -> None:
        try:
            self._u = self._mean.take()
        except RuntimeError:  # a second tick at this epoch (an outage's catch-up): no new samples
            pass
        if not view.outage:
            g = self.tdl.step(self._u, tick.tau)
            y = delta_p_e(view)
            if self.config.frame == "window":
                y = to_window(y, self._heading)
            self.tdl.feed(y)
            self._rows.append((view.t, g, y))
        elif self.model is not None:
            self._pred.append((tick.tau, self.tdl.predict(self._u, tick.tau, self.model)))

    def _commit(self, last_gps: float) -> None:
        """The update window ended: its rows up to the last fix train the model if it is trusted."""
        rows = [r for r in self._rows if r[0] <= last_gps + TOL]
        self._rows = []
        if not self._trusted or len(rows) < self.config.min_rows:
            return
        self.training.add(np.array([r[1] for r in rows]), np.array([r[2] for r in rows]))
        self.model, self.chosen = select(self.training, self.config.regressor, self._candidates,
                                         self.config.layout.q, self.config.guard)
        self.fits += 1
        self.picks += self.model is not None

    def _corrected(self, view: EpochView) -> tuple[float, float, float]:
        assert view.window.ains is not None and view.window.start is not None, _STARTED
        tau = view.t - view.window.start
        # in floats, by the formulas of ``from_window`` and ``metres_to_state``: the same bits at a
        # fraction of the cost, every epoch of an outage
        tau1, y1 = self._pred[-1]
        e, n, u = y1.tolist()
        if len(self._pred) == 2:  # extrapolate the last two 1 Hz predictions to this epoch
            tau0, y0 = self._pred[0]
            e0, n0, u0 = y0.tolist()
            ahead, step = tau - tau1, tau1 - tau0
            e, n, u = e + (e - e0) * ahead / step, n + (n - n0) * ahead / step, u + (u - u0) * ahead / step
        if self.config.frame == "window":
            e, n = _turned_back(e, n, *self._sin_cos)
        lat, lon, h = view.window.ains.nav[0:3].tolist()
        dpc = view.window.delta_p_c.tolist()
        per_north, per_east, _ = state_per_metre(lat, h)
        return lat - dpc[0] - n * per_north, lon - dpc[1] - e * per_east, h - dpc[2] - u


def method_parts(method: Method | str, config: NavConfig, hybrid: HybridConfig | None = None) -> MethodParts:
    """The navigator parts of a composed method (``fusion.methods``) with a de-noiser, a learner or an
    aid; ``hybrid`` overrides its settings other than the learner and the constraints. Without a
    learner the guard is 0 (no model is ever used): ``kf-nhc`` is the constraints alone, so a table
    tells their share from the learner's."""
    if isinstance(method, str):
        method = parse(method)
    learner = method.learner
    base = hybrid or HybridConfig()
    cfg = dataclasses.replace(base, regressor=learner or base.regressor,
                              candidates=base.candidates if base.regressor == (learner or base.regressor)
                              else None,
                              constraints=(base.constraints or ConstraintNoise()) if method.constrained
                              else None,
                              odometer=(base.odometer or OdometerNoise()) if method.odometer else None,
                              guard=base.guard if learner else 0.0)
    stage = None
    if method.denoise is not None:
        name, tilt_raw = IMU_STAGES[method.denoise]
        stage = DenoisingStage(name, config.imu_rate, raw=tilt_gyros(config.mount) if tilt_raw else ())
    return MethodParts(method.filter, stage, Hybrid(cfg, np.array(config.mount), config), method.odometer)
