"""fusion.hybrid: the LSSVM-NARX/KF hybrid's bookkeeping, its de-noising stage, and whole drives through
the navigator: near-zero outage error with perfect sensors, the hand-overs in both directions, the
vehicle constraints against the same hybrid without them, and the learner's gain on an IMU with systematic
errors only (in the window's axes, not in east-north-up)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from firmware_sim.compass_model import KVH_C100, CompassModel, compass_headings
from firmware_sim.errors import IMU440, imu_output
from firmware_sim.gps_model import SUPERSTAR2, GpsModel, gps_fixes
from firmware_sim.streams import cut, solution
from firmware_sim.trajectory import generate
from fusion import earth, methods
from fusion.hybrid import (
    FRAMES,
    Begin,
    Bounded,
    End,
    HybridConfig,
    Schedule,
    Tick,
    TrainingSet,
    free_run,
    from_window,
    method_parts,
    select,
    to_window,
)
from fusion.imu_stage import DenoisingStage
from fusion.kf import ImuNoise
from fusion.methods import register
from fusion.narx import NarxLayout, SecondMean, training_rows
from fusion.navigator import NavConfig, Navigator, frames_from_arrays
from fusion.outages import horizontal_error, remove_gps
from fusion.sliding import denoise_windows

# --- Schedule and TrainingSet on synthetic sequences ---------------------------------------------------


def run_schedule(sched: Schedule, epochs: list[tuple[float, float, bool]]) -> list:
    out = []
    for t, start, outage in epochs:
        out.extend((t, ev) for ev in sched.epoch(t, start, outage))
    return out


def navigator_like(t_end: float, outages: list[tuple[float, float]], window: float = 45.0, dt: float = 0.05,
                   t0: float = 45.0, timeout: float = 1.5) -> list[tuple[float, float, bool]]:
    """The (t, window start, outage) a navigator reports per epoch: a window every ``window`` s while GPS
    is up, an outage window from the last fix once ``timeout`` s passed without one, a new window when
    GPS returns."""
    out, start, outage = [], t0, False
    for k in range(round((t_end - t0) / dt) + 1):
        t = t0 + k * dt
        lost = next(((a, b) for a, b in outages if a < t < b + 1e-9), None)
        if outage and lost is None:
            outage, start = False, t
        elif not outage and lost is not None and t - lost[0] > timeout:
            outage, start = True, lost[0]
        elif not outage and lost is None and t - start >= window - 1e-6:
            start = t
        out.append((t, start, outage))
    return out


def test_schedule_ticks_once_a_second_and_trusts_windows_after_settling():
    events = run_schedule(Schedule(settle=30.0), navigator_like(45.0 + 3 * 45.0, []))
    begins = [ev for _, ev in events if type(ev) is Begin]
    assert [b.start for b in begins] == pytest.approx([45.0, 90.0, 135.0, 180.0])
    assert [b.trusted for b in begins] == [False, True, True, True]  # the first starts at alignment
    ends = [ev for _, ev in events if type(ev) is End]
    assert len(ends) == 3 and not any(e.outage for e in ends)
    # 45 rows per window: ticks 0..44, at start + k
    ticks = [(t, ev) for t, ev in events if type(ev) is Tick]
    first = [(t, ev) for t, ev in ticks if 45.0 - 1e-6 <= t < 90.0 - 1e-6]
    assert [ev.k for _, ev in first] == list(range(45))
    assert all(t == pytest.approx(45.0 + ev.k) and ev.tau == ev.k for t, ev in first)


def test_schedule_through_an_outage_and_back():
    events = run_schedule(Schedule(settle=30.0), navigator_like(400.0, [(200.0, 245.0)]))
    begins = [(t, ev) for t, ev in events if type(ev) is Begin]
    kinds = [(round(ev.start, 2), ev.outage, ev.trusted) for _, ev in begins]
    assert kinds == [(45.0, False, False), (90.0, False, True), (135.0, False, True), (180.0, False, True),
                     (200.0, True, False),  # outage window from the last fix
                     (245.05, False, False),  # GPS back: the filter converges again
                     (290.05, False, True), (335.05, False, True), (380.05, False, True)]
    t_detect = next(t for t, ev in begins if ev.outage)
    assert t_detect == pytest.approx(201.55)  # the first epoch more than 1.5 s after the last fix
    # the ticks the outage window missed (tau 0 and 1) come at once, at the detection epoch
    at_detect = [ev for t, ev in events if t == t_detect]
    assert [type(ev) for ev in at_detect] == [End, Begin, Tick, Tick]
    assert [ev.k for ev in at_detect[2:]] == [0, 1]
    ticks = [ev for t, ev in events if type(ev) is Tick and 201.0 < t < 245.0]
    assert [ev.k for ev in ticks] == list(range(45))  # one per second since the last fix, tau 0..44


def test_training_set_keeps_the_most_recent_windows():
    ts = TrainingSet(keep=2)
    for i, n in enumerate((45, 30, 45)):
        ts.add(np.full((n, 4), float(i)), np.full((n, 3), float(i)))
    assert ts.added == 3 and len(ts.windows) == 2 and ts.rows == 75
    x, y = ts.arrays()
    assert x.shape == (75, 4) and np.all(x[:30] == 1.0) and np.all(y[30:] == 2.0)
    with pytest.raises(ValueError):
        ts.add(np.zeros((5, 4)), np.zeros((5, 2)))
    with pytest.raises(ValueError):
        TrainingSet(keep=0)


METHODS_CANDIDATES = ({"r": 10.0, "bandwidth": 3 * math.sqrt(57)},
                      {"r": 100.0, "bandwidth": 10 * math.sqrt(57)})


def windows_of(f, n_windows: int = 3, n: int = 45, seed: int = 0) -> TrainingSet:
    """NARX rows of windows whose delta P_E follows ``f(tau, imu)`` (east, north, up)."""
    rng = np.random.default_rng(seed)
    ts = TrainingSet(keep=n_windows)
    for _ in range(n_windows):
        imu = rng.standard_normal((n, 6)) * 0.3
        tau = np.arange(n, dtype=float)
        y = f(tau, imu)
        ts.add(training_rows(NarxLayout(), y, imu, tau), y)
    return ts


def test_select_keeps_a_model_that_predicts_held_out_windows_and_refuses_noise():
    # A target the inputs determine (a growth driven by the longitudinal accel and by time) is learned...
    def growth(tau, imu):
        return np.column_stack([0.004 * tau**2 * (1 + imu[:, 0]), 0.002 * tau**2, 0.01 * tau])

    ts = windows_of(growth)
    model, opts = select(ts, "lssvm", METHODS_CANDIDATES, 5)
    assert model is not None and opts is not None
    x, y = ts.windows[-1]
    err = free_run(model, x, 5) - y
    assert np.sqrt(np.mean(err[:, :2] ** 2)) < 0.3 * np.sqrt(np.mean(y[:, :2] ** 2))

    # ...a target of random sign per window is not: predicting nothing is better.
    rng = np.random.default_rng(1)

    def random_drift(tau, imu):
        return np.outer(tau**2, rng.standard_normal(3) * 0.05)

    assert select(windows_of(random_drift, 4), "lssvm", METHODS_CANDIDATES, 5) == (None, None)


def test_window_axes_are_along_left_up_of_the_start_heading():
    east, north = np.array([1.0, 0.0, 5.0]), np.array([0.0, 1.0, 5.0])
    # heading east (90 deg): east is along, north is to the left; heading north: east is to the right
    np.testing.assert_allclose(to_window(east, math.pi / 2), [1.0, 0.0, 5.0], atol=1e-15)
    np.testing.assert_allclose(to_window(north, math.pi / 2), [0.0, 1.0, 5.0], atol=1e-15)
    np.testing.assert_allclose(to_window(east, 0.0), [0.0, -1.0, 5.0], atol=1e-15)
    rng = np.random.default_rng(2)
    y = rng.standard_normal((20, 3)) * 30.0
    for heading in rng.uniform(0.0, 2 * math.pi, 5):
        np.testing.assert_allclose(from_window(to_window(y, heading), heading), y, atol=1e-12)
    with pytest.raises(ValueError):
        HybridConfig(frame="ned")


def test_an_error_fixed_in_the_vehicle_axes_is_learned_in_the_window_axes_only():
    # The same residual in every window (a drift to the right growing with tau^2, as a residual tilt or
    # bias fixed in the vehicle's axes gives), the vehicle heading another way in each window: in ENU the
    # drift points elsewhere each time and the body-frame inputs cannot tell where, so no model passes.
    headings = iter((0.3, 2.0, 4.1, 5.5))

    def right_drift(tau, imu, frame):
        y = np.column_stack([0.002 * tau**2 * (1 + 0.2 * imu[:, 0]), -0.01 * tau**2, 0.0 * tau])
        return y if frame == "window" else from_window(y, next(headings))

    model, _ = select(windows_of(lambda t, u: right_drift(t, u, "window"), 4), "lssvm", METHODS_CANDIDATES, 5)
    assert model is not None
    enu = windows_of(lambda t, u: right_drift(t, u, "enu"), 4)
    assert select(enu, "lssvm", METHODS_CANDIDATES, 5) == (None, None)


def test_a_model_is_bounded_by_its_training_and_needs_three_windows():
    def growth(tau, imu):
        return np.column_stack([0.004 * tau**2 * (1 + imu[:, 0]), 0.002 * tau**2, 0.01 * tau])

    assert select(windows_of(growth, 2), "lssvm", METHODS_CANDIDATES, 5) == (None, None)
    assert select(windows_of(growth, 2), "lssvm", METHODS_CANDIDATES, 5, guard=None)[0] is not None
    ts = windows_of(growth)
    model, _ = select(ts, "lssvm", METHODS_CANDIDATES, 5)
    y = ts.arrays()[1]
    np.testing.assert_allclose(model.bound, np.abs(y).max(axis=0))
    g = ts.windows[-1][0][-1]  # the last row: delta P_E near the largest, so a tighter bound clips it
    raw = model.model.predict(g).reshape(3)
    tight = Bounded(model.model, 0.5 * np.abs(raw))
    np.testing.assert_allclose(tight.predict(g), 0.5 * raw)


def test_free_run_feeds_its_own_outputs_back():
    class Echo:  # the last inner input plus one: the recursion counts up only if it is fed back
        def predict(self, g):
            return g[:3] + 1.0

    x = np.zeros((7, 57))
    y = free_run(Echo(), x, 5)
    np.testing.assert_array_equal(y[:, 0], np.arange(1.0, 8.0))


# --- the de-noising stage -------------------------------------------------------------------------------


def test_denoising_stage_equals_the_batch_windows_at_the_same_times():
    rng = np.random.default_rng(5)
    n = 700
    t = np.arange(n) / 100.0
    x = np.column_stack([np.sin(t * (k + 1)) for k in range(6)]) + 0.05 * rng.standard_normal((n, 6))
    stage = DenoisingStage("wavelet")
    out = []
    for i in range(n):
        out.extend(stage.push(t[i], tuple(x[i, :3]), tuple(x[i, 3:])))
        if i + 1 >= 256:  # once the first window has filled, no sample waits longer than the latency
            assert len(out) >= i + 1 - 31
    out.extend(stage.flush())
    assert [o[0] for o in out] == list(t)
    got = np.array([np.concatenate([o[1], o[2]]) for o in out])
    np.testing.assert_allclose(got, denoise_windows(x, "wavelet"), rtol=0, atol=1e-12)
    assert stage.latency == pytest.approx(0.31)


def test_denoising_stage_passes_the_tilt_gyros_through_raw_at_their_times():
    from fusion.imu_stage import tilt_gyros

    assert tilt_gyros(NavConfig().mount) == (3, 4)  # IMU-440: sensor z is down, the yaw gyro
    assert tilt_gyros([[0, 0, 1], [0, 1, 0], [-1, 0, 0]]) == (4, 5)  # sensor x up: gyro x senses yaw
    rng = np.random.default_rng(6)
    n = 600
    t = np.arange(n) / 100.0
    x = np.column_stack([np.sin(t * (k + 1)) for k in range(6)]) + 0.05 * rng.standard_normal((n, 6))
    stages = DenoisingStage("eitf"), DenoisingStage("eitf", raw=(3, 4))
    outs = [], []
    for i in range(n):
        for stage, out in zip(stages, outs, strict=True):
            out.extend(stage.push(t[i], tuple(x[i, :3]), tuple(x[i, 3:])))
    for stage, out in zip(stages, outs, strict=True):
        out.extend(stage.flush())
    full, partial = (np.array([np.concatenate([o[1], o[2]]) for o in out]) for out in outs)
    assert [o[0] for o in outs[1]] == list(t)
    np.testing.assert_array_equal(partial[:, 3:5], x[:, 3:5])  # raw, each at its own time
    np.testing.assert_array_equal(partial[:, [0, 1, 2, 5]], full[:, [0, 1, 2, 5]])  # channels alone
    assert not np.allclose(full[:, 3:5], x[:, 3:5])
    with pytest.raises(ValueError):
        DenoisingStage("eitf", raw=(6,))


# --- whole drives ---------------------------------------------------------------------------------------

ZERO = dict(random_walk=0.0, bias_instability=0.0, gm_sigma=0.0, turn_on_bias=0.0, scale_factor=0.0,
            misalignment=0.0, temp_coeff=0.0)
PERFECT_IMU = IMU440.replace(gyro=ZERO, accel=ZERO, vibration=None, quantize=False)
PERFECT_COMPASS = CompassModel(noise=0.0, drift_sigma=0.0, deviation=(0.0, 0.0), disturbance_rate=0.0,
                               zone_size=0.0, resolution=1e-9)
FINE_GPS = GpsModel(sigma_h=0.02, sigma_v=0.02, sigma_vel_h=0.005, sigma_vel_v=0.005, multipath_rate=0.0)
FAST = HybridConfig(candidates=({"r": 10.0, "bandwidth": 3 * math.sqrt(57)},
                                {"r": 100.0, "bandwidth": 10 * math.sqrt(57)}))
# The filter told the truth about the sensors: without it KF1 reads its own IMU-440 noise model into a
# perfect IMU's biases (0.2 mg of bias estimate left the INS drifting 1.8 m in 45 s).
PERFECT_NOISE = ImuNoise(accel_vrw=1e-4, vibration_vrw=0.0, gyro_arw=1e-6, accel_bias_sigma=1e-6,
                         gyro_bias_sigma=1e-8, accel_turn_on=1e-5, gyro_turn_on=1e-7)


def simulated(duration: float, imu_model=IMU440, compass_model=KVH_C100, gps_model=SUPERSTAR2, seed: int = 0):
    """Frames and truth of the first ``duration`` s of the suburban drive (GPS gaps at 0-45 and 276-282 s)."""
    truth = cut(generate("suburban", 100.0), duration)
    s = np.random.SeedSequence(seed).generate_state(3)
    imu = imu_output(truth, imu_model, seed=int(s[0]))
    gps = gps_fixes(truth, gps_model, seed=int(s[1]))
    compass = compass_headings(truth, compass_model, seed=int(s[2]))
    frames = list(frames_from_arrays(imu.to_array(), gps.to_array(), compass.to_array()))
    return frames, solution(truth), NavConfig(declination=truth.scenario.start.declination)


def drive_through(method: str, frames, config: NavConfig, outage: tuple[float, float]):
    """Step the navigator over the frames with GPS removed in ``outage``; the solutions and the hybrid."""
    nav = Navigator(method, config)
    sols = []
    for f in remove_gps(frames, [outage]):
        sols.extend(nav.step(f))
    sols.extend(nav.finish())
    return sols, nav.parts.corrector


def as_rows(sols) -> np.ndarray:
    from drivers.frames import SolutionFrame, to_array

    return to_array([s for s in sols if isinstance(s, SolutionFrame)], SolutionFrame)


def test_every_hybrid_method_is_registered_with_the_navigator():
    NAV_METHODS = {n: methods.resolve(n) for n in methods.names()}
    METHODS = [m.name for m in methods.composed() if not m.plain]  # the hybrid's
    assert {"rbf-kf", "lssvm-narx-kf", "wavelet-lssvm-narx-kf", "eitf-lssvm-narx-kf",
            "eitf-lssvm-narx-kf-nhc"} <= set(METHODS)
    assert set(METHODS) <= set(NAV_METHODS)
    parts = NAV_METHODS["eitf-lssvm-narx-kf"](NavConfig())
    assert isinstance(parts.imu_stage, DenoisingStage) and parts.imu_stage.denoiser.method == "eitf"
    assert NAV_METHODS["lssvm-narx-kf"](NavConfig()).imu_stage is None
    assert NAV_METHODS["eitf-lssvm-narx-kf-nhc"](NavConfig()).corrector.constraints is not None
    assert parts.imu_stage.raw == ()
    assert NAV_METHODS["eitf-ay-lssvm-narx-kf-nhc"](NavConfig()).imu_stage.raw == (3, 4)


register("test-lssvm-narx-kf", lambda c: method_parts("lssvm-narx-kf", c, FAST))
# unguarded: always predicts, so the perfect run exercises the prediction path whatever the learner says
register("test-lssvm-narx-kf-always",
         lambda c: method_parts("lssvm-narx-kf", c, dataclasses.replace(FAST, guard=None)))
register("test-lssvm-narx-kf-nhc", lambda c: method_parts("lssvm-narx-kf-nhc", c, FAST))

OUTAGE = (335.0, 380.0)


@pytest.fixture(scope="module")
def perfect_run():
    frames, truth, config = simulated(430.0, PERFECT_IMU, PERFECT_COMPASS, FINE_GPS)
    config = dataclasses.replace(config, imu=PERFECT_NOISE)
    sols, hybrid = drive_through("test-lssvm-narx-kf-always", frames, config, OUTAGE)
    return as_rows(sols), [s.aiding for s in sols], truth, hybrid


def test_perfect_sensors_give_near_zero_outage_error(perfect_run):
    sol, aiding, truth, hybrid = perfect_run
    err = horizontal_error(sol, truth)
    inside = (sol["t"] >= OUTAGE[0]) & (sol["t"] <= OUTAGE[1])
    # A perfect IMU aided by a perfect compass drifts only from the state KF1 handed over (2 cm GPS fixes:
    # 6 cm in this outage for the plain KF); the learner, trained on windows whose delta P_E stayed small,
    # can add at most about the largest target it saw: 0.1 m + that, and well under a metre (0.38 m here).
    assert hybrid.model is not None
    assert sum(a == "predicted" for a in aiding) > 850
    largest = max(float(np.hypot(y[:, 0], y[:, 1]).max()) for _, y in hybrid.training.windows)
    assert inside.sum() > 850 and err[inside].max() < min(0.1 + largest, 1.0)


def test_training_bookkeeping_on_a_real_run(perfect_run):
    _, _, _, hybrid = perfect_run
    # windows from alignment (45 s): 45 untrusted, 90, 135, 180, 225 trusted; 270 cut at the natural gap
    # (276 s) with 6 rows (< MIN_ROWS: dropped); after it one untrusted window, then the outage at 335 s.
    assert hybrid.training.added == 4 and hybrid.fits == 4
    assert [w[0].shape for w in hybrid.training.windows] == [(45, 57)] * 4
    for x, y in hybrid.training.windows:
        np.testing.assert_array_equal(x[:, 15 + 6], np.arange(45.0))  # tau(t) column, 0..44 s
        np.testing.assert_allclose(y[0], 0.0, atol=1e-6)  # delta P_E is zero at a window's start
        np.testing.assert_array_equal(x[1:, 0:3], y[:-1])  # inner input lag 1 = the previous target


def jumps(sol: np.ndarray) -> np.ndarray:
    """Per epoch, how far the solution moved beyond what its own velocity explains (m, horizontal)."""
    lat, lon = sol["lat"], sol["lon"]
    rm, rn = earth.radii(lat[:-1])
    de = np.diff(lon) * (rn + sol["height"][:-1]) * np.cos(lat[:-1])
    dn = np.diff(lat) * (rm + sol["height"][:-1])
    dt = np.diff(sol["t"])
    v = 0.5 * (sol["vel_enu"][1:] + sol["vel_enu"][:-1])
    return np.hypot(de - v[:, 0] * dt, dn - v[:, 1] * dt)


def test_hand_over_both_ways_without_a_jump(perfect_run):
    sol, aiding, truth, _ = perfect_run
    j = jumps(sol)
    err = horizontal_error(sol, truth)
    predicted = np.array([a == "predicted" for a in aiding], dtype=np.int8)
    edges = np.flatnonzero(np.diff(predicted))  # last epoch before each switch
    entries, exits = edges[::2] + 1, edges[1::2]
    # the drive's own gap at 276 s and the 45 s outage, each detected at the first epoch more than 1.5 s
    # after the last fix (275 s and 334 s: fixes come once a second)
    np.testing.assert_allclose(sol["t"][entries], [275.0 + 1.55, OUTAGE[0] - 1.0 + 1.55], atol=1e-6)
    for first, last in zip(entries, exits, strict=True):
        # Update -> prediction: the output changes by KF2's delta P_C (zero at the restart) plus the
        # predicted delta P_E at tau = 1.5 s, both bounded by 1.5 s of A-INS drift: under 0.1 m here.
        assert j[first - 1] < 0.1
        # Prediction -> update: by the hybrid's error at the end of the outage plus the fix's (2 cm).
        assert j[last] < err[last] + 0.1
        assert j[first - 40 : last + 40].max() < err[last] + 0.1


@pytest.fixture(scope="module")
def realistic():
    return simulated(600.0, seed=4)


OUTAGES = [(335.0, 380.0), (480.0, 525.0)]


def test_constraints_cut_the_outage_error(realistic):
    # Fixed seed 4, two 45 s outages of the suburban drive (realistic IMU-440, Superstar II, C100), one
    # run per method: with NHC and ZUPT the mean RMS outage error must be under 0.6 of the same hybrid's
    # without them.
    frames, truth, config = realistic
    rms = {}
    for method in ("test-lssvm-narx-kf", "test-lssvm-narx-kf-nhc"):
        nav = Navigator(method, config)
        rows = [s for f in remove_gps(frames, OUTAGES) for s in nav.step(f)]
        sol = as_rows(rows)
        err = horizontal_error(sol, truth)
        inside = [(sol["t"] >= a) & (sol["t"] <= b) for a, b in OUTAGES]
        rms[method] = [float(np.sqrt(np.mean(err[m] ** 2))) for m in inside]
    assert np.mean(rms["test-lssvm-narx-kf-nhc"]) < 0.6 * np.mean(rms["test-lssvm-narx-kf"]), rms


def test_kf_nhc_is_the_constraints_without_a_learner() -> None:
    from fusion import hybrid

    m = methods.parse("kf-nhc")
    learner, denoise, constrained = m.learner, m.denoise, m.constrained
    assert (learner, denoise, constrained) == (None, None, True)
    parts = hybrid.method_parts("kf-nhc", NavConfig())
    assert parts.corrector.config.guard == 0.0 and parts.corrector.config.constraints is not None
    rng = np.random.default_rng(0)
    training = hybrid.TrainingSet()
    for _ in range(3):  # a target a linear model fits exactly: still no model at guard 0
        x = rng.normal(size=(45, NarxLayout().width))
        training.add(x, x[:, :3] * 0.5)
    layout_q = NarxLayout().q
    candidates = hybrid.CANDIDATES["lssvm"]
    assert hybrid.select(training, "lssvm", candidates, layout_q, guard=0.0) == (None, None)
    assert hybrid.select(training, "lssvm", candidates, layout_q, guard=None)[0] is not None


def test_the_learner_takes_away_what_repeats_once_the_white_noise_is_gone():
    # The suburban drive of unit 1 with the IMU-440's systematic errors only (no angle or velocity random
    # walk, no vibration): what KF2 cannot see then repeats from window to window in the vehicle's axes,
    # and the paper's learner, always predicting, cuts the KF's mean outage RMS (20.0 -> 12.7 m here). In
    # the paper's east-north-up axes the same learner gains nothing (20.1 m): benchmarks/error_sources.py.
    from firmware_sim.streams import drive
    from fusion import outages

    systematic = IMU440.replace(gyro={"random_walk": 0.0}, accel={"random_walk": 0.0}, vibration=None)
    d = drive("suburban", seed=1, imu_model=systematic)
    frames = list(frames_from_arrays(d.imu.to_array(), d.gps.to_array(), d.compass.to_array()))
    config = NavConfig(declination=math.radians(d.metadata["declination_deg"]))
    t0 = frames[0].t
    starts = outages.auto_outages(frames[-1].t - t0, outages.gps_fix_times(frames) - t0, 45.0, 8)
    for frame in FRAMES:
        register(f"test-paper-{frame}",
                 lambda c, f=frame: method_parts("lssvm-narx-kf", c, HybridConfig(guard=None, frame=f)))
    r = outages.evaluate(frames, d.truth, starts, ["kf", "test-paper-window", "test-paper-enu"], 45.0, config)
    rms = {m: v["rms"] for m, v in r["mean"].items()}
    assert rms["test-paper-window"] < 0.8 * rms["kf"], rms
    assert rms["test-paper-window"] < 0.8 * rms["test-paper-enu"], rms


def test_second_mean_of_rows_added_at_once_is_the_mean_of_them_added_one_by_one_to_the_bit():
    # magnitudes from 1e-8 to 1e8: a different order of the additions would round differently
    rng = np.random.default_rng(3)
    one, rows = SecondMean(), SecondMean()
    for _ in range(40):
        epoch = rng.normal(size=(5, 6)) * 10.0 ** rng.integers(-8, 9, (5, 6))
        for row in epoch:
            one.add(row)
        rows.add_rows(epoch)
        if rng.random() < 0.2:
            assert one.take().tobytes() == rows.take().tobytes()
    assert one.take().tobytes() == rows.take().tobytes()
