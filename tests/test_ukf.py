"""The unscented INS/GPS filter: GPS-level accuracy, a measurably different outage from the KF's, SPD
covariance through a drive, the second-order mean of a large heading error that the KF's linear model
misses, heading wrap, error <-> state round trip, kernels = twin."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from drivers.frames import ImuFrame, SolutionFrame, to_array
from fusion import _ins_kernels, _kf_kernels, _ukf_kernels
from fusion.ins import IMU440_TO_BODY, attitude, nav_state
from fusion.kf import ImuNoise, Kf, initial_covariance
from fusion.navigator import Navigator, run
from fusion.outages import remove_gps
from fusion.ukf import Ukf
from tests.test_kf import assert_filter_kernels_agree
from tests.test_navigator import errors_enu, simulate, with_windows

DEG = math.pi / 180.0
OUTAGE = (240.0, 285.0)  # s; a 45 s outage with a turn in it, GPS from the start up to it


def prior(heading=0.6, heading_std=3 * DEG):
    nav = nav_state(0.55, 2.07, 20.0, (8.0, 12.0, 0.3), 0.02, -0.01, heading)
    p = initial_covariance(nav[0], nav[2], (3, 3, 3), (0.2, 0.2, 0.2), (1 * DEG, 1 * DEG, heading_std),
                           ImuNoise())
    return nav, p


def horizontal(err, sel):
    return np.sqrt(np.mean(np.sum(err[sel, :2] ** 2, axis=1)))


@pytest.fixture(scope="module")
def drive():
    """A 290 s simulated drive with GPS cut over ``OUTAGE``: the KF's solution by ``run``, the UKF's by
    ``Navigator.step`` with the minimum eigenvalue and asymmetry of KF1's and KF2's P every 1000 frames."""
    sim = simulate(seconds=290.0)
    frames = list(remove_gps(sim.frames, [OUTAGE]))
    with with_windows(Ukf) as method:  # the ukf method's solutions, with its KF2 windows running
        nav = Navigator(method, sim.config)
    sol, checks = [], []
    for k, f in enumerate(frames):
        sol.extend(nav.step(f))
        if nav.kf1 is not None and type(f) is ImuFrame and k % 1000 == 0:
            checks.extend((np.linalg.eigvalsh(p).min() / np.abs(p).max(), np.abs(p - p.T).max())
                          for p in (nav.kf1.p, nav.window.kf.p))
    sol.extend(nav.finish())
    assert type(nav.kf1) is Ukf and type(nav.window.kf) is Ukf  # KF2 of the ukf method is a UKF too
    return sim, run("kf", frames, sim.config), to_array(sol, SolutionFrame), checks


def test_with_gps_the_horizontal_error_stays_at_the_gps_noise_level(drive):
    sim, _, ukf, _ = drive
    err = errors_enu(ukf, sim.truth)
    sel = (ukf["t"] > 60.0) & (ukf["t"] < OUTAGE[0])
    fixes = sim.gps
    used = fixes.valid & (fixes.t > 60.0) & (fixes.t < OUTAGE[0])
    assert horizontal(err, sel) <= np.sqrt(np.mean(np.sum(fixes.error_enu[used, :2] ** 2, axis=1)))
    assert np.all(ukf["pos_std_enu"][sel, :2] < 3.0)


def test_in_an_outage_it_differs_measurably_from_the_kf_but_not_wildly(drive):
    sim, kf, ukf, _ = drive
    assert_allclose(ukf["t"], kf["t"])
    sel = (kf["t"] >= OUTAGE[0]) & (kf["t"] < OUTAGE[1])
    e_kf, e_ukf = errors_enu(kf, sim.truth), errors_enu(ukf, sim.truth)
    assert horizontal(e_ukf - e_kf, sel) > 0.01  # m: the two trajectories are not the same filter
    rms_kf, rms_ukf = horizontal(e_kf, sel), horizontal(e_ukf, sel)
    assert rms_kf > 5.0  # a real outage: the INS drifted
    assert abs(rms_ukf - rms_kf) < 0.5 * rms_kf


def test_covariance_stays_symmetric_positive_definite_through_the_drive(drive):
    checks = drive[3]
    assert len(checks) > 40
    assert all(low > 0.0 and asym == 0.0 for low, asym in checks)


def test_the_time_update_carries_the_second_order_mean_of_a_large_heading_error():
    # 10 s of 1 m/s^2 forward acceleration with a 20 deg (1 sigma) heading error and nothing else: the
    # velocity error along the track has the mean (1 - E[cos psi]) a t, which the KF's linear model puts at
    # zero; the truth here is Gauss-Hermite quadrature over psi through the same mechanization
    sigma = 20 * DEG
    nav0 = nav_state(0.55, 2.07, 20.0, (0.0, 0.0, 0.0), 0.0, 0.0, 0.6)  # level: no gravity leaks in
    p0 = np.diag(np.full(15, 1e-24))
    p0[8, 8] = sigma**2
    samples = np.zeros((5, 7))
    samples[:, 0], samples[:, 1], samples[:, 3] = 0.01, 1.0, -_ins_kernels.gravity(nav0[0], nav0[2])
    prev = samples[0, 1:].copy()
    zero_q = np.zeros(15)
    nodes, weights = np.polynomial.hermite_e.hermegauss(24)
    weights /= weights.sum()
    quad = [_ukf_kernels.perturbed(nav0, np.r_[np.zeros(8), s * sigma, np.zeros(6)]) for s in nodes]
    filters = {m: (nav0.copy(), np.zeros(15), p0.copy()) for m in (_ukf_kernels, _kf_kernels)}
    for _ in range(200):
        for mod, (nav, x, p) in filters.items():
            mod.propagate(nav, x, p, samples, prev, IMU440_TO_BODY, zero_q, 600.0, 800.0)
        for q in quad:
            _ins_kernels.propagate(q, samples, prev, IMU440_TO_BODY)
    nav = filters[_ukf_kernels][0]
    track = nav[3:5] / np.linalg.norm(nav[3:5])
    mean_true = sum(w * (_ukf_kernels.error_of(nav, q)[3:5] @ track)
                    for w, q in zip(weights, quad, strict=True))
    assert mean_true == pytest.approx(10.0 * (1.0 - math.exp(-sigma**2 / 2)), rel=0.05)  # the analytic value
    assert filters[_ukf_kernels][1][3:5] @ track == pytest.approx(mean_true, rel=0.2)
    assert abs(filters[_kf_kernels][1][3:5] @ track) < 1e-6 * mean_true


@pytest.mark.parametrize("wrap", [False, True])
def test_heading_update_across_plus_minus_pi_is_the_small_update_it_is(wrap):
    # INS 179.5 deg, compass -179.5 deg: 1 deg apart, the same update as 10.5 deg against 9.5 deg
    ins_heading, compass = (179.5 * DEG, -179.5 * DEG) if wrap else (10.5 * DEG, 11.5 * DEG)
    nav, p = prior(heading=ins_heading, heading_std=5 * DEG)
    ukf = Ukf(p)
    assert ukf.update_heading(nav, compass)
    # the compass reads 1 deg further clockwise: true = exp([psi x]) C_ins with psi_u (anticlockwise) -1 deg
    gain = p[8, 8] / (p[8, 8] + ukf.aiding.compass**2)
    assert ukf.x[8] == pytest.approx(-1 * DEG * gain, rel=0.02)
    assert ukf.p[8, 8] < p[8, 8]


def test_heading_sigma_points_straddling_pi_average_to_the_ins_heading():
    # a wide heading spread about 180 deg: the mean prediction is near 180 deg, not near 0 (as a naive
    # mean of +-179 deg would be), so a compass agreeing with the INS changes nothing
    nav, p = prior(heading=math.pi, heading_std=10 * DEG)
    ukf = Ukf(p)
    assert ukf.update_heading(nav, attitude(nav)[2])
    assert abs(ukf.x[8]) < 1e-3 * DEG


def test_a_covariance_rounded_to_semidefinite_still_gets_a_factor():
    _, p = prior()
    p[0, 1] = p[1, 0] = math.sqrt(p[0, 0] * p[1, 1])  # latitude and longitude errors fully correlated
    lo = _ukf_kernels.sqrt_cov(p)
    d = np.sqrt(np.diag(p))
    assert_allclose((lo @ lo.T) / np.outer(d, d), p / np.outer(d, d), atol=1e-11)


@given(st.lists(st.floats(-1.0, 1.0), min_size=15, max_size=15))
def test_an_error_applied_to_a_state_is_read_back(unit):
    nav, p = prior()
    scale = np.sqrt(np.diag(p)) * 10.0  # up to 10 sigma: 30 deg of heading, 50 mg, 2.5 deg/s
    e = np.array(unit) * scale
    assert_allclose(_ukf_kernels.error_of(nav, _ukf_kernels.perturbed(nav, e)) / scale, e / scale, atol=1e-9)


def test_gps_update_is_the_kf_update_where_the_measurement_is_linear():
    # position and velocity of a sigma point's state are linear in its error: unscented = KF update
    nav, p = prior()
    kf, ukf = Kf(p), Ukf(p)
    fix = nav[0:6] + np.array([3e-7, -2e-7, 2.0, 0.1, -0.05, 0.02])
    sigma = np.array([3, 3, 5, 0.05, 0.05, 0.1])
    assert kf.update_gps(nav, fix, sigma) and ukf.update_gps(nav, fix, sigma)
    assert_allclose(ukf.x, kf.x, rtol=1e-7, atol=1e-9 * np.abs(kf.x).max())
    assert_allclose(ukf.p, kf.p, rtol=1e-6, atol=1e-9 * np.abs(kf.p).max())


def test_kernels_agree_with_their_numpy_twin():
    nav, p = prior()
    assert_filter_kernels_agree(_ukf_kernels, nav, p, seed=5)
