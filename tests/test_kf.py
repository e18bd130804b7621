"""The 15-state KF: accuracy with GPS, NEES consistency, heading wrap, gating, P stays SPD, kernels = twin."""

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.stats import chi2

from drivers.frames import GpsFrame, ImuFrame
from firmware_sim.compass_model import KVH_C100
from firmware_sim.errors import IMU440
from firmware_sim.gps_model import SUPERSTAR2
from firmware_sim.trajectory import generate
from fusion import _ins_kernels, _kf_kernels, earth
from fusion._twin_kernels import interpreted
from fusion.ins import IMU440_TO_BODY, nav_state
from fusion.kf import AidingNoise, ImuNoise, Kf, initial_covariance
from fusion.navigator import Navigator, run
from tests.test_navigator import errors_enu, simulate, with_windows

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def drive():
    return simulate(seconds=300.0)


def test_with_gps_the_horizontal_error_stays_at_the_gps_noise_level(drive):
    sol = run("kf", drive.frames, drive.config)
    err = errors_enu(sol, drive.truth)
    kf_rms = np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1)[sol["t"] > 60.0]))
    fixes = drive.gps
    used = fixes.valid & (fixes.t > 60.0) & (fixes.t <= 300.0)
    gps_rms = np.sqrt(np.mean(np.sum(fixes.error_enu[used, :2] ** 2, axis=1)))
    assert kf_rms <= gps_rms
    assert np.all(sol["pos_std_enu"][sol["t"] > 60.0, :2] < 3.0)  # and knows it is within that


def test_nees_within_its_95_percent_band_over_simulated_drives():
    # sensors with the errors the filter models (white noise, turn-on bias, Gauss-Markov drift; white GPS
    # and compass noise): the horizontal position NEES, every 10 s after the first minute, 4 drives
    imu = IMU440.replace(vibration=None, quantize=False,
                         thermal=dataclasses.replace(IMU440.thermal, wander_sigma=0.0, self_heating=0.0),
                         gyro={"scale_factor": 0.0, "misalignment": 0.0, "temp_coeff": 0.0,
                               "bias_instability": 0.0},
                         accel={"scale_factor": 0.0, "misalignment": 0.0, "temp_coeff": 0.0,
                                "bias_instability": 0.0})
    gps = dataclasses.replace(SUPERSTAR2, tau=1e-3, multipath_rate=0.0, sigma_v=3.0)
    compass = dataclasses.replace(KVH_C100, noise=1.0 * DEG, drift_sigma=0.0, deviation=(0.0, 0.0),
                                  disturbance_rate=0.0, zone_size=0.0, resolution=1e-6)
    nees = []
    for seed in range(4):
        sim = simulate(seconds=300.0, seed=seed, imu=imu, gps=gps, compass=compass)
        sol = run("kf", sim.frames, sim.config)
        e = errors_enu(sol, sim.truth)
        pick = (np.round(sol["t"] * 20).astype(int) % 200 == 0) & (sol["t"] > 60.0)
        nees.extend(np.sum((e[pick, :2] / sol["pos_std_enu"][pick, :2]) ** 2, axis=1))
    n = len(nees)
    lo, hi = chi2.ppf([0.025, 0.975], 2 * n) / n
    assert lo < np.mean(nees) < hi, f"mean NEES {np.mean(nees):.2f} outside [{lo:.2f}, {hi:.2f}]"


def level_filter(heading_deg):
    nav = nav_state(0.55, 2.07, 20.0, (0.0, 0.0, 0.0), 0.0, 0.0, heading_deg * DEG)
    p0 = initial_covariance(nav[0], nav[2], (3, 3, 3), (0.1, 0.1, 0.1), (1 * DEG, 1 * DEG, 5 * DEG),
                            ImuNoise())
    return nav, Kf(p0)


@pytest.mark.parametrize(("ins_deg", "compass_deg"), [(359.5, 0.5), (0.5, 359.5), (180.0, -178.0)])
def test_heading_innovation_wraps_around(ins_deg, compass_deg):
    nav, kf = level_filter(ins_deg)
    assert kf.update_heading(nav, compass_deg * DEG)
    expected = ((ins_deg - compass_deg + 180.0) % 360.0 - 180.0) * DEG  # INS - compass, the short way
    gain = 25.0 / (25.0 + 1.0)  # psi_u variance (5 deg)^2 against the compass's (1 deg)^2
    assert kf.x[8] == pytest.approx(expected * gain, rel=1e-6)


def test_a_gps_jump_is_rejected_by_the_gate(drive):
    jump = 60.0 / earth.A  # 60 m north, for three fixes (multipath)
    frames = [dataclasses.replace(f, lat=f.lat + jump) if type(f) is GpsFrame and f.lat is not None
              and 200.0 <= f.t < 203.0 else f for f in drive.frames]
    nav = Navigator("kf", drive.config)
    sol = []
    for f in frames:
        sol.extend(nav.step(f))
    assert nav.kf1.gps_gate.total_rejected >= 3
    t = np.array([s.t for s in sol])
    lat = np.array([s.lat for s in sol])
    i = np.searchsorted(t, 204.0)
    i_truth = round(t[i] * drive.truth.rate)
    assert abs(lat[i] - drive.truth.lat[i_truth]) * earth.A < 10.0  # the solution did not follow the jump


def test_covariance_stays_symmetric_positive_definite(drive):
    with with_windows() as method:  # KF2 runs too
        nav = Navigator(method, drive.config)
    checked = 0
    for k, f in enumerate(drive.frames):
        nav.step(f)
        if nav.kf1 is not None and type(f) is ImuFrame and k % 997 == 0:
            for p in (nav.kf1.p, nav.window.kf.p):
                assert_allclose(p, p.T, rtol=0, atol=0)
                assert np.linalg.eigvalsh(p).min() > 0.0
            checked += 1
    assert checked > 20


def assert_filter_kernels_agree(kernels, nav: np.ndarray, p: np.ndarray, seed: int) -> None:
    """One epoch's time update, a GPS and a compass update through a filter's numba kernels and through
    the same code interpreted by numpy (``_twin_kernels``): the same numbers (KF and UKF tests use it)."""
    twin = interpreted(kernels.__name__)
    x = np.linspace(-1e-3, 1e-3, 15) * np.sqrt(np.diag(p))
    rng = np.random.default_rng(seed)
    samples = np.column_stack([np.full(5, 0.01), rng.normal([0.3, 0.1, -9.8], 0.1, (5, 3)),
                               rng.normal(0.0, 0.02, (5, 3))])
    prev = samples[0, 1:].copy()
    qc = ImuNoise().qc()
    pairs = [(nav.copy(), x.copy(), p.copy()) for _ in range(2)]
    for (n, xx, pp), mod in zip(pairs, (kernels, twin), strict=True):
        mod.propagate(n, xx, pp, samples, prev, IMU440_TO_BODY, qc, 600.0, 800.0)
        fix = n[0:6] + np.array([2e-7, -1e-7, 1.5, 0.05, -0.02, 0.1])
        mod.gps_update(xx, pp, n, fix, np.array([3, 3, 5, 0.05, 0.05, 0.1]), math.inf)
        mod.heading_update(xx, pp, n, 0.6, 1 * DEG, math.inf)
    for a, b in zip(pairs[0], pairs[1], strict=True):
        assert_allclose(a, b, rtol=1e-10, atol=1e-14 * np.abs(b).max())


def test_kernels_agree_with_their_numpy_twin(drive):
    nav, _ = level_filter(33.0)
    nav[3:6] = (8.0, 12.0, 0.3)
    p = initial_covariance(nav[0], nav[2], (3, 3, 3), (0.2, 0.2, 0.2), (1 * DEG, 1 * DEG, 3 * DEG),
                           ImuNoise())
    assert_filter_kernels_agree(_kf_kernels, nav, p, seed=3)


def test_gating_off_accepts_everything():
    nav, kf = level_filter(10.0)
    kf = Kf(kf.p, aiding=AidingNoise(gate=1.0))
    assert kf.update_heading(nav, 190.0 * DEG)  # 180 deg off, accepted when the gate is off


def test_error_model_matches_the_mechanization():
    # an INS started with a known error (position, velocity, attitude, biases) and the true INS run over
    # the same perfect samples (1 s in a turn): their difference follows the KF's x -> Phi x
    truth = generate("suburban")
    f_s, w_s = truth.sensor_axes()
    k0 = 17500
    true = nav_state(truth.lat[k0], truth.lon[k0], truth.height[k0], truth.vel_enu[k0], truth.roll[k0],
                     truth.pitch[k0], truth.heading[k0])
    x = np.array([2e-7, -3e-7, 1.5, 0.1, -0.05, 0.08, 1e-3, -2e-3, 3e-3,
                  2e-3, -1e-3, 3e-3, 2e-5, -1e-5, 3e-5])  # propagated in place to Phi x
    wrong = true.copy()
    wrong[0:6] += x[0:6]
    wrong[6:10] = _ins_kernels.quat_mul(_ins_kernels.rotvec_quat(-x[6:9]), true[6:10])  # (I - [psi x]) C
    wrong[10:16] -= x[9:15]  # the estimates miss the biases by x
    p = np.eye(15) * 1e-6
    prev = np.concatenate([f_s[k0], w_s[k0]])
    for e in range(20):
        sl = slice(k0 + 1 + 5 * e, k0 + 6 + 5 * e)
        samples = np.column_stack([np.full(5, 0.01), f_s[sl], w_s[sl]])
        _kf_kernels.propagate(true, x, p, samples, prev, IMU440_TO_BODY, np.zeros(15), 600.0, 800.0)
        _ins_kernels.propagate(wrong, samples, prev, IMU440_TO_BODY)
        prev = samples[-1, 1:7].copy()
    m = _ins_kernels.quat_dcm(wrong[6:10]) @ _ins_kernels.quat_dcm(true[6:10]).T  # I - [psi x]
    psi = -0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    actual = np.concatenate([wrong[0:6] - true[0:6], psi, true[10:16] - wrong[10:16]])
    # biases: the model's Gauss-Markov decay over 1 s (1/600, 1/800) against the INS's fixed estimates
    assert_allclose(x, actual, rtol=2e-3)
