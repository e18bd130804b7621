"""Navigator: live step and batch run agree, alignment at rest and moving, a lagging IMU stage, the method
registry, the KF2 / A-INS windows. ``simulate`` builds the frames of a simulated drive for the other
fusion tests too."""

import contextlib
import dataclasses
import functools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from drivers.frames import SOLUTION_DTYPE, GpsFrame, HeadingFrame, ImuFrame, SolutionFrame, to_array
from firmware_sim.compass_model import KVH_C100, compass_headings
from firmware_sim.errors import IMU440, imu_output
from firmware_sim.gps_model import SUPERSTAR2, gps_fixes
from firmware_sim.trajectory import Truth, generate
from fusion import earth
from fusion.kf import Kf
from fusion.methods import register, unregister
from fusion.navigator import MethodParts, NavConfig, Navigator, frames_from_arrays, run

DEG = math.pi / 180.0


@dataclass
class Sim:
    truth: Truth
    truth_array: np.ndarray  # SOLUTION_DTYPE
    frames: list
    gps: object  # GpsFixes
    config: NavConfig


def simulate(scenario="suburban", start=0.0, seconds=300.0, seed=1, imu=IMU440, gps=SUPERSTAR2,
             compass=KVH_C100) -> Sim:
    """Frames of ``seconds`` of a scenario from ``start`` (s), with the simulation's sensor models (run
    over the drive up to the end of the slice only)."""
    end = start + seconds
    truth = _truth(scenario, end)
    keep = (truth.t >= start - 1e-9) & (truth.t <= end + 1e-9)
    imu_a = imu_output(truth, imu, seed=seed).to_array()[keep]
    fixes = gps_fixes(truth, gps, seed=seed)
    gps_a = fixes.to_array()
    gps_a = gps_a[(gps_a["t"] >= start) & (gps_a["t"] <= end)]
    hd = compass_headings(truth, compass, seed=seed).to_array()
    hd = hd[(hd["t"] >= start) & (hd["t"] <= end)]
    frames = list(frames_from_arrays(imu_a, gps_a, hd))
    config = NavConfig(declination=truth.scenario.start.declination)
    return Sim(truth, truth_array(truth), frames, fixes, config)


def truth_array(truth: Truth) -> np.ndarray:
    """The truth as SOLUTION_DTYPE (position, velocity, heading), what the outage errors are taken from."""
    ta = np.zeros(len(truth.t), SOLUTION_DTYPE)
    ta["t"], ta["lat"], ta["lon"], ta["height"] = truth.t, truth.lat, truth.lon, truth.height
    ta["vel_enu"], ta["heading"] = truth.vel_enu, truth.heading
    return ta


@functools.lru_cache(maxsize=4)
def _truth(scenario: str, end: float) -> Truth:
    full = generate(scenario)
    n = int(np.searchsorted(full.t, end + 1e-9))
    return dataclasses.replace(full, **{f.name: getattr(full, f.name)[:n] for f in dataclasses.fields(full)
                                        if isinstance(getattr(full, f.name), np.ndarray)})


def errors_enu(sol: np.ndarray, truth: Truth) -> np.ndarray:
    """Solution minus truth (m, ENU) at the solution times (which are truth sample times)."""
    i = np.round(sol["t"] * truth.rate).astype(int)
    rm, rn = earth.radii(truth.lat[i])
    return np.stack([(sol["lon"] - truth.lon[i]) * (rn + truth.height[i]) * np.cos(truth.lat[i]),
                     (sol["lat"] - truth.lat[i]) * (rm + truth.height[i]), sol["height"] - truth.height[i]],
                    axis=1)


@pytest.fixture(scope="module")
def drive():
    return simulate(seconds=240.0)


@contextlib.contextmanager
def with_windows(filter: type[Kf] = Kf):
    """The name of a method registered while the block runs: ``filter`` alone, with a corrector that
    reads nothing and corrects nothing, so that its KF2 / A-INS windows run (a method without a corrector
    keeps only their schedule) and its solutions are the filter's."""
    name = f"{filter.__name__.lower()}-with-windows"
    register(name, lambda config: MethodParts(filter, corrector=lambda view: None))
    try:
        yield name
    finally:
        unregister(name)


def test_step_and_run_give_the_same_solutions(drive):
    nav = Navigator("kf", drive.config)
    live = []
    for f in drive.frames:
        live.extend(nav.step(f))
    live.extend(nav.finish())
    batch = run("kf", drive.frames, drive.config)
    assert len(batch) > 20 * 150
    assert_array_equal(to_array(live, type(live[0])), batch)
    assert {s.aiding for s in live} >= {"gps", "compass", "none"}
    assert all(s.kind == "kf" for s in live)


def test_solutions_come_at_20_hz_after_a_static_alignment(drive):
    nav = Navigator("kf", drive.config)
    sol = run("kf", drive.frames, drive.config)
    assert_allclose(np.diff(sol["t"]), 0.05, atol=1e-9)
    for f in drive.frames:
        nav.step(f)
        if nav.alignment is not None:
            break
    assert nav.alignment.mode == "static"  # the suburban drive waits 45 s for its first fix at rest
    truth = drive.truth
    i = round(sol["t"][0] * truth.rate)
    assert abs(sol["t"][0] - 45.0) < 0.1
    head_err = (sol["heading"][0] - truth.heading[i] + math.pi) % (2 * math.pi) - math.pi
    assert abs(head_err) < 3 * DEG  # compass: 0.3 deg noise + deviation + drift, declination applied
    assert abs(sol["roll"][0] - truth.roll[i]) < 1 * DEG
    assert abs(sol["pitch"][0] - truth.pitch[i]) < 1 * DEG


def test_moving_alignment_from_gps_track():
    sim = simulate(start=200.0, seconds=90.0)
    assert sim.truth.speed[20000] > 5.0  # moving from the first frame
    nav = Navigator("kf", sim.config)
    sol = []
    for f in sim.frames:
        sol.extend(nav.step(f))
    assert nav.alignment.mode == "moving"
    sol = to_array(sol, type(sol[0]))
    assert sol["t"][0] < 202.0  # aligned at the first fix
    err = errors_enu(sol, sim.truth)
    assert np.hypot(err[:, 0], err[:, 1]).max() < 15.0


class Delay:
    """An IMU stage that hands every sample on ``lag`` samples late (as the sliding de-noiser does)."""

    def __init__(self, lag: int) -> None:
        self.held: deque = deque()
        self.lag = lag

    def push(self, t, accel, gyro):
        self.held.append((t, accel, gyro))
        return [self.held.popleft()] if len(self.held) > self.lag else []

    def push_rows(self, rows):
        out = [s for r in rows for s in self.push(r[0], r[1:4], r[4:7])]
        return np.array([(t, *a, *g) for t, a, g in out], dtype=np.float64).reshape(-1, 7)

    def flush(self):
        out = list(self.held)
        self.held.clear()
        return out


def test_a_lagging_imu_stage_changes_nothing_but_the_delivery(drive):
    register("kf-delayed", lambda config: MethodParts(Kf, imu_stage=Delay(31)))
    try:
        delayed = run("kf-delayed", drive.frames, drive.config)
    finally:
        unregister("kf-delayed")
    # aiding waits for the lagging INS, so the solutions are those of the undelayed run
    assert_array_equal(delayed, run("kf", drive.frames, drive.config))


def test_registry_adds_methods_and_refuses_unknown_names(drive):
    shift = 10.0 / earth.A  # 10 m north in latitude

    def corrector(view):
        return view.ins.nav[0] + shift, view.ins.nav[1], view.ins.nav[2]

    register("kf-north", lambda config: MethodParts(Kf, corrector=corrector))
    try:
        moved = run("kf-north", drive.frames[:30000], drive.config)
    finally:
        unregister("kf-north")
    base = run("kf", drive.frames[:30000], drive.config)
    assert_allclose(moved["lat"] - base["lat"], shift, rtol=1e-6)
    with pytest.raises(ValueError, match=r"known: .*kf"):
        Navigator("nonesuch")


def test_kf2_windows_restart_every_45_s_and_at_an_outage(drive):
    frames = [dataclasses.replace(f, mode="none", lat=None, lon=None, height=None, vel_enu=None)
              if type(f) is GpsFrame and 180.0 <= f.t < 225.0 else f for f in drive.frames]
    with with_windows() as method:
        nav = Navigator(method, drive.config)
    starts = []
    pc = []
    for f in frames:
        nav.step(f)
        if nav.window.active and (not starts or nav.window.start != starts[-1]):
            starts.append(nav.window.start)
        if nav.outage and type(f) is ImuFrame:
            pc.append(np.hypot(*nav.window.delta_p_c_enu[:2]))
    gaps = np.diff(starts)
    assert_allclose(gaps[:2], 45.0, atol=1.01)  # training windows while GPS is up
    assert any(abs(s - 179.0) < 1.01 for s in starts)  # the outage window begins at the last fix
    assert pc and max(pc) > 0.0  # KF2's delta P_C grows from zero during the outage (compass only)
    assert nav.outage is False  # GPS is back at the end


def test_a_method_without_a_corrector_runs_no_windows_and_the_same_solutions(drive):
    """The windows' open-loop filters reach no solution of a plain method: it keeps their schedule only
    (the same starts and outage flags as with them running), and every solution is the same to the bit,
    fed frame by frame and by ``run``."""
    frames = [dataclasses.replace(f, mode="none", lat=None, lon=None, height=None, vel_enu=None)
              if type(f) is GpsFrame and 150.0 <= f.t < 195.0 else f for f in drive.frames]
    with with_windows() as method:
        windowed = Navigator(method, drive.config)
        batch = run(method, frames, drive.config)
    plain = Navigator("kf", drive.config)
    sols: dict[str, list] = {"with": [], "without": []}
    schedule: dict[str, list] = {"with": [], "without": []}
    for f in frames:
        for key, nav in (("with", windowed), ("without", plain)):
            sols[key].extend(nav.step(f))
            schedule[key].append((nav.window.start, nav.outage))
    assert windowed.window.kf is not None and plain.window.kf is None and plain.window.ains is None
    assert schedule["with"] == schedule["without"]
    assert any(outage for _, outage in schedule["without"])  # the cut made an outage window
    assert len({start for start, _ in schedule["without"]}) >= 4
    assert_array_equal(to_array(sols["without"], SolutionFrame), to_array(sols["with"], SolutionFrame))
    assert_array_equal(run("kf", frames, drive.config), batch)


def test_a_compass_reading_between_epochs_is_brought_to_the_epoch_by_the_turn_rate(drive):
    nav = Navigator("kf", drive.config)
    for f in drive.frames[:6000]:
        nav.step(f)
    nav.ins.nav[6:10] = (1.0, 0.0, 0.0, 0.0)  # level, heading north
    nav.ins.nav[13:16] = 0.0
    samples = np.zeros((5, 7))
    samples[:, 6] = -0.5  # sensor z is down: turning left (counter-clockwise seen from above) at 0.5 rad/s
    assert nav._heading_forward(1.0, 0.1, samples) == pytest.approx(1.0 - 0.05)


def test_magnetic_headings_use_the_sentence_variation_or_the_configured_declination(drive):
    frames = drive.frames[:8000]
    base = run("kf", frames, drive.config)
    decl = drive.config.declination
    # the same readings as HDG sentences carrying variation (and a deviation part) but a wrong
    # configured declination, and as true headings (HDT): the solutions are the same
    as_hdg = [dataclasses.replace(f, kind="HDG", heading=f.heading - 0.01, deviation=0.01, variation=decl)
              if type(f) is HeadingFrame else f for f in frames]
    as_hdt = [dataclasses.replace(f, kind="HDT", heading=f.heading + decl, true=True)
              if type(f) is HeadingFrame else f for f in frames]
    wrong = dataclasses.replace(drive.config, declination=decl + 0.2)
    for other in (as_hdg, as_hdt):
        sol = run("kf", other, wrong)
        assert_allclose(sol["heading"], base["heading"], atol=1e-9)
    assert np.abs(run("kf", frames, wrong)["heading"] - base["heading"]).max() > 0.05


def test_an_imu_at_another_rate_is_integrated_at_its_own():
    # A perfect IMU at 120 Hz (the WID car's Xsens), real GPS and compass models: at the navigator's
    # default 100 Hz every sample would be integrated over 10 ms instead of 8.3, 20 % too much motion.
    from firmware_sim.streams import cut
    from fusion.navigator import imu_rate
    from fusion.outages import horizontal_error, remove_gps

    truth = cut(generate("suburban", 120.0), 200.0)
    zero = dict(random_walk=0.0, bias_instability=0.0, gm_sigma=0.0, turn_on_bias=0.0, scale_factor=0.0,
                misalignment=0.0, temp_coeff=0.0)
    imu = imu_output(truth, IMU440.replace(gyro=zero, accel=zero, vibration=None, quantize=False), seed=1)
    frames = list(frames_from_arrays(imu.to_array(), gps_fixes(truth, SUPERSTAR2, seed=1).to_array(),
                                     compass_headings(truth, KVH_C100, seed=1).to_array()))
    assert imu_rate(frames) == pytest.approx(120.0, rel=1e-9)
    base = NavConfig(declination=truth.scenario.start.declination)
    right = base.at_rate(120.0)
    assert (right.imu_rate, right.epoch_samples) == (120.0, 6)
    ta = truth_array(truth)
    outage = (150.0, 180.0)
    worst = {}
    for name, config in (("right", right), ("default", base)):
        sol = run("kf", remove_gps(frames, [outage]), config)
        inside = (sol["t"] >= outage[0]) & (sol["t"] <= outage[1])
        worst[name] = float(horizontal_error(sol, ta)[inside].max())
    # at its rate the outage is the GPS hand-over's and the compass's error (14 m at worst here, as for a
    # perfect IMU at 100 Hz); at the default rate 199 m
    assert worst["right"] < 20.0 and worst["default"] > 5 * worst["right"], worst
    with pytest.raises(ValueError):
        base.at_rate(0.0)
