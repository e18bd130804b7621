"""The UKF over the 15-state error model: like the KF where the models are linear, comparable with GPS."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fusion import _ukf_kernels
from fusion._twin_kernels import interpreted
from fusion.ins import IMU440_TO_BODY, nav_state
from fusion.kf import ImuNoise, Kf, initial_covariance
from fusion.navigator import run
from fusion.ukf import Ukf
from tests.test_navigator import errors_enu, simulate

DEG = math.pi / 180.0


def prior(heading_std=3 * DEG):
    nav = nav_state(0.55, 2.07, 20.0, (8.0, 12.0, 0.3), 0.02, -0.01, 0.6)
    p = initial_covariance(nav[0], nav[2], (3, 3, 3), (0.2, 0.2, 0.2), (1 * DEG, 1 * DEG, heading_std),
                           ImuNoise())
    return nav, p


def test_gps_update_equals_the_kf_update():
    nav, p = prior()
    kf, ukf = Kf(p), Ukf(p)
    fix = nav[0:6] + np.array([3e-7, -2e-7, 2.0, 0.1, -0.05, 0.02])
    sigma = np.array([3, 3, 5, 0.05, 0.05, 0.1])
    assert kf.update_gps(nav, fix, sigma) and ukf.update_gps(nav, fix, sigma)
    assert_allclose(ukf.x, kf.x, rtol=1e-7, atol=1e-12 * np.abs(kf.x).max())
    assert_allclose(ukf.p, kf.p, rtol=1e-6, atol=1e-9 * np.abs(kf.p).max())


@pytest.mark.parametrize(("heading_std", "rtol"), [(0.5 * DEG, 1e-3), (20 * DEG, 0.2)])
def test_heading_update_linear_for_small_errors_and_not_for_large(heading_std, rtol):
    nav, p = prior(heading_std)
    kf, ukf = Kf(p), Ukf(p)
    assert kf.update_heading(nav, 0.6 + 2 * heading_std) and ukf.update_heading(nav, 0.6 + 2 * heading_std)
    assert_allclose(ukf.x[8], kf.x[8], rtol=rtol)
    if heading_std > 10 * DEG:  # the sigma points see the wrap-free but curved heading: results differ
        assert abs(ukf.x[8] - kf.x[8]) > 1e-6 * abs(kf.x[8])
    assert np.linalg.eigvalsh(ukf.p).min() > 0.0


def test_ukf_is_comparable_to_the_kf_with_gps():
    sim = simulate(seconds=200.0)
    rms = {}
    for m in ("kf", "ukf"):
        sol = run(m, sim.frames, sim.config)
        e = errors_enu(sol, sim.truth)[sol["t"] > 60.0]
        rms[m] = np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))
    assert rms["ukf"] == pytest.approx(rms["kf"], rel=0.1)
    assert rms["ukf"] < 6.0


def test_kernels_agree_with_their_numpy_twin():
    twin = interpreted("fusion._ukf_kernels")
    nav, p = prior()
    x = np.linspace(-1e-3, 1e-3, 15) * np.sqrt(np.diag(p))
    rng = np.random.default_rng(5)
    samples = np.column_stack([np.full(5, 0.01), rng.normal([0.3, 0.1, -9.8], 0.1, (5, 3)),
                               rng.normal(0.0, 0.02, (5, 3))])
    prev = samples[0, 1:].copy()
    qc = ImuNoise().qc()
    pairs = [(nav.copy(), x.copy(), p.copy()) for _ in range(2)]
    for (n, xx, pp), mod in zip(pairs, (_ukf_kernels, twin), strict=True):
        mod.propagate(n, xx, pp, samples, prev, IMU440_TO_BODY, qc, 600.0, 800.0)
        fix = n[0:6] + np.array([2e-7, -1e-7, 1.5, 0.05, -0.02, 0.1])
        mod.gps_update(xx, pp, n, fix, np.array([3, 3, 5, 0.05, 0.05, 0.1]), math.inf)
        mod.heading_update(xx, pp, n, 0.6, 1 * DEG, math.inf)
    for a, b in zip(pairs[0], pairs[1], strict=True):
        assert_allclose(a, b, rtol=1e-10, atol=1e-14 * np.abs(b).max())
