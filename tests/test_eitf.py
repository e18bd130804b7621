"""fusion.eitf: the Hurst estimator on exact fGn, thresholds and interval shrinkage on hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.vibration import fgn, fgn_autocovariance
from fusion import _eitf_kernels, _emd_kernels
from fusion._twin_kernels import interpreted
from fusion.denoise import channels_denoiser
from fusion.eitf import (
    MAD_TO_SIGMA,
    MIN_BLOCKS,
    aggregated_std,
    eitf,
    eitf_channels,
    hurst,
    imf_variances,
    interval_threshold,
    rho,
    shrink,
    thresholds,
)
from fusion.emd import emd

HURSTS = [0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
REALISATIONS = 16


def estimates(h: float, corrected: bool) -> np.ndarray:
    rng = np.random.default_rng(int(h * 1000))
    return np.array([hurst(fgn(4096, h, rng)[:, 0], corrected=corrected) for _ in range(REALISATIONS)])


def test_fgn_has_the_autocovariance_of_eq_8():
    # Ensemble average over many short realisations: long memory makes one long record converge slowly.
    rng = np.random.default_rng(3)
    for h in (0.3, 0.7, 0.9):
        x = np.sqrt(2.0) * fgn(32, h, rng, columns=10000).T  # variance 2
        cov = x.T @ x / x.shape[0]
        got = [np.mean(np.diag(cov, k)) for k in range(6)]
        np.testing.assert_allclose(got, fgn_autocovariance(np.arange(6), h, 2.0), atol=0.06)
    np.testing.assert_allclose(fgn_autocovariance([0, 1, 2, 7], 0.5), [1, 0, 0, 0], atol=1e-15)


def test_aggregation_follows_steps_1_to_4():
    x = np.arange(300, dtype=float)
    sizes, stds, counts = aggregated_std(x)
    assert list(sizes) == [1, 2, 4] and list(counts) == [300, 150, 75]  # 37 < 64 points ends it
    assert stds[0] == pytest.approx(np.std(x))
    assert stds[1] == pytest.approx(np.std(0.5 * (x[0::2] + x[1::2])))


def test_hurst_on_hand_computed_cases():
    # Samples in equal pairs: aggregation keeps sigma, so s * sigma_s doubles with s: H = 1.
    pairs = np.repeat(np.random.default_rng(0).standard_normal(64), 2)
    assert hurst(pairs) == pytest.approx(1.0, abs=1e-12)
    # (2, 0, 0, -2) repeated: sigma_1 = sqrt(2); pair means (1, -1): sigma_2 = 1; two points: H = 0.5.
    assert hurst(np.tile([2.0, 0.0, 0.0, -2.0], 32)) == pytest.approx(0.5, abs=1e-12)
    with pytest.raises(ValueError, match="128"):
        hurst(np.ones(100))


@pytest.mark.parametrize("h", HURSTS)
def test_bias_corrected_hurst_within_0_05_of_true_fgn(h):
    e = estimates(h, corrected=True)
    assert abs(e.mean() - h) < 0.02
    assert np.all(np.abs(e - h) < 0.1)
    assert np.mean(np.abs(e - h) < 0.05) >= 0.75


@pytest.mark.parametrize("h", HURSTS[:-1])
def test_papers_hurst_within_0_05_of_true_fgn_up_to_h_0_8(h):
    e = estimates(h, corrected=False)
    assert abs(e.mean() - h) < 0.05
    assert np.mean(np.abs(e - h) < 0.05) >= 0.75


def test_papers_hurst_reads_low_for_strong_long_memory():
    # Documented limitation: sigma_s about the sample mean hides low-frequency variance at coarse s.
    bias = estimates(0.9, corrected=False).mean() - 0.9
    assert -0.07 < bias < -0.025


def test_white_noise_gives_h_near_one_half():
    rng = np.random.default_rng(11)
    for _ in range(5):
        assert hurst(rng.standard_normal(4096)) == pytest.approx(0.5, abs=0.05)


def test_rho_of_eq_14():
    assert rho(0.5) == 2.01
    assert rho(0.9) == pytest.approx(2.01 + 0.08 + 0.12 * 0.16)


def test_thresholds_hand_computed():
    # |IMF1| has median 0.6745 (V1 = 1), |IMF2| median 1.349 (V2 = 4); IMF3 from eq. 14 with H = 0.5.
    imfs = np.array(
        [
            [0.6745, -0.6745, 0.1, -5.0, 0.6745, -0.2, 3.0, -0.6745],
            [1.349, -1.349, 0.0, 9.0, -1.349, 1.349, -0.5, 2.0],
            [0.3, -0.3, 0.3, -0.3, 0.3, -0.3, 0.3, -0.3],
        ]
    )
    np.testing.assert_allclose(imf_variances(imfs, 0.5), [1.0, 4.0, 2.01**-2], rtol=1e-12)
    root = math.sqrt(2 * math.log(8))  # 2.0393...
    np.testing.assert_allclose(thresholds(imfs, 0.5), [root, 2 * root, root / 2.01], rtol=1e-12)
    # H = 0.8: IMF M > 2 scale by rho^((H - 1)(M - 1)) from Th_1 (eq. 16)
    four = np.vstack([imfs, imfs[2]])
    th = thresholds(four, 0.8)
    np.testing.assert_allclose(th[2:], root * rho(0.8) ** (-0.2 * np.array([2, 3])), rtol=1e-12)


def test_shrink_of_eq_17_hand_computed():
    # Th = 1: d = 2 gives (2 - 1) - (2 / (1 + e) - 1) = 1.4621171573; |d| < Th gives 0; odd symmetry.
    got = shrink([2.0, -2.0, 0.5, -0.99, 1.0, 50.0], 1.0)
    np.testing.assert_allclose(got, [1.4621171573, -1.4621171573, 0, 0, 0, 50.0], atol=1e-9)
    literal = (2.0 - 1.0) - (2.0 / (1.0 + math.exp(1.0)) - 1.0)
    assert got[0] == pytest.approx(literal, abs=1e-14)


def test_interval_threshold_hand_computed():
    d = np.array([0.2, 0.5, 2.0, 0.4, -0.3, -0.6, -0.2, 0.1, 1.5, 0.0, -3.0])
    gain_2 = 1.4621171573 / 2.0  # extremum 2 -> g(2)
    g_15 = 0.5 + math.tanh(0.25)  # extremum 1.5: a = 0.5
    g_3 = 2.0 + math.tanh(1.0)  # extremum 3: a = 2
    expected = [0.2 * gain_2, 0.5 * gain_2, 1.4621171573, 0.4 * gain_2, 0, 0, 0,
                0.1 * g_15 / 1.5, g_15, 0.0, -g_3]
    np.testing.assert_allclose(interval_threshold(d, 1.0), expected, atol=1e-9)


def reference_interval_threshold(d: np.ndarray, th: float) -> np.ndarray:
    """Plain-numpy reading of the same rule: runs of one sign, scaled by eq. (17) at their extremum."""
    out = np.zeros_like(d)
    sign = np.sign(d)
    edges = np.flatnonzero(np.diff(sign)) + 1
    for run in np.split(np.arange(d.shape[0]), edges):
        if sign[run[0]] == 0:
            continue
        peak = d[run][np.argmax(np.abs(d[run]))]
        if abs(peak) >= th:
            out[run] = d[run] * shrink([peak], th)[0] / peak
    return out


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 300), st.integers(0, 2**31), st.floats(0.01, 3.0))
def test_interval_kernel_matches_numpy_and_python(n, seed, th):
    d = np.random.default_rng(seed).standard_normal(n)
    d[np.abs(d) < 0.05] = 0.0  # exact zeros split runs too
    expected = reference_interval_threshold(d, th)
    np.testing.assert_allclose(interval_threshold(d, th), expected, atol=1e-12)
    np.testing.assert_allclose(_emd_kernels.interval_shrink.py_func(d, th), expected, atol=1e-12)


def test_interval_threshold_keeps_zero_crossings_continuous():
    t = np.arange(400)
    d = np.sin(2 * np.pi * t / 50) * (1 + t / 100)
    out = interval_threshold(d, 1.5)
    assert np.max(np.abs(np.diff(out))) <= np.max(np.abs(np.diff(d))) + 1e-12
    assert np.all(np.abs(out) <= np.abs(d)) and np.all(out * d >= 0)  # shrinks toward zero, never flips


def test_eitf_reconstructs_from_thresholded_imfs_and_residue():
    rng = np.random.default_rng(5)
    t = np.arange(512) / 100
    x = np.sin(2 * np.pi * 0.3 * t) + 0.1 * rng.standard_normal(512)
    h = hurst(x)
    parts = emd(x)
    th = thresholds(parts[:-1], h)
    expected = parts[-1] + sum(interval_threshold(d, t_) for d, t_ in zip(parts[:-1], th, strict=True))
    np.testing.assert_allclose(eitf(x), expected, atol=1e-12)
    assert np.sqrt(np.mean((eitf(x) - np.sin(2 * np.pi * 0.3 * t)) ** 2)) < 0.1
    np.testing.assert_array_equal(eitf(np.linspace(0, 1, 200)), np.linspace(0, 1, 200))


def test_short_windows_take_white_noise_h():
    x = np.sin(np.arange(64) * 0.3) + np.random.default_rng(1).standard_normal(64) * 0.1
    np.testing.assert_array_equal(eitf(x), eitf(x, h=0.5))
    assert eitf(np.array([1.0, 2.0])).shape == (2,)


def test_signal_dominated_window_reads_long_memory():
    # Step 1 measures motion and noise together: smooth motion makes H near 1 (see eitf's docstring).
    t = np.arange(1024) / 100
    x = np.sin(2 * np.pi * 0.25 * t) + 0.1 * np.random.default_rng(2).standard_normal(1024)
    assert hurst(x) > 0.95


def reference_hurst(x: np.ndarray, corrected: bool) -> float:
    """Eqs. (9)-(12) in numpy: np.std per aggregation level, np.polyfit for the slope."""
    sizes, stds, counts, a, s = [], [], [], x, 1
    while a.shape[0] >= MIN_BLOCKS:
        sizes.append(s)
        stds.append(np.std(a))
        counts.append(a.shape[0])
        half = a.shape[0] // 2
        a, s = 0.5 * (a[0 : 2 * half : 2] + a[1 : 2 * half : 2]), 2 * s
    log_s, log_spread = np.log10(sizes), np.log10(np.multiply(sizes, stds))
    h = np.polyfit(log_s, log_spread, 1)[0]
    for _ in range(6 if corrected else 0):
        shrink_ = np.sqrt(1.0 - np.array(counts, dtype=float) ** (2.0 * min(h, 0.99) - 2.0))
        h = np.polyfit(log_s, log_spread - np.log10(shrink_), 1)[0]
    return float(h)


@settings(max_examples=40, deadline=None)
@given(st.integers(128, 2000), st.integers(0, 2**31), st.sampled_from([0.3, 0.5, 0.9]), st.booleans())
def test_hurst_is_the_least_squares_fit_of_eq_12(n, seed, h, corrected):
    x = fgn(n, h, np.random.default_rng(seed))[:, 0] * 3.0 + 1.0
    assert hurst(x, corrected=corrected) == pytest.approx(reference_hurst(x, corrected), abs=1e-12)


def test_eitf_kernels_equal_their_numpy_twin():
    twin = interpreted(_eitf_kernels.__name__)
    rng = np.random.default_rng(8)
    x = np.cumsum(rng.standard_normal((140, 2)), axis=0) + np.sin(np.arange(140) * 0.9)[:, None]
    for corrected in (False, True):
        assert _eitf_kernels.hurst(x[:, 0].copy(), MIN_BLOCKS, corrected) == pytest.approx(
            twin.hurst(x[:, 0].copy(), MIN_BLOCKS, corrected), abs=1e-12)
    parts = emd(x[:, 1])
    th, th_twin = np.empty(parts.shape[0]), np.empty(parts.shape[0])
    _eitf_kernels.thresholds(parts, parts.shape[0] - 1, 0.7, MAD_TO_SIGMA, th)
    twin.thresholds(parts, parts.shape[0] - 1, 0.7, MAD_TO_SIGMA, th_twin)
    np.testing.assert_allclose(th[:-1], th_twin[:-1], rtol=1e-12)
    fast, slow = np.empty_like(x), np.empty_like(x)
    args = (True, MIN_BLOCKS, MAD_TO_SIGMA, 0.1, 1000, 50.0, 1e-8, 2)
    assert _eitf_kernels.eitf_columns(x, fast, np.nan, *args) == _eitf_kernels.FINE
    assert twin.eitf_columns(x, slow, np.nan, *args) == twin.FINE
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12 * np.abs(x).max())


def test_eitf_channels_is_eitf_of_each_column():
    rng = np.random.default_rng(9)
    x = np.sin(np.arange(300)[:, None] * [0.05, 0.2, 0.4]) + 0.1 * rng.standard_normal((300, 3))
    x[:, 2] = np.round(x[:, 2] * 20) / 20  # quantised like sensor data
    for options in ({}, {"h": 0.6}, {"corrected_hurst": True}):
        got = eitf_channels(x, **options)
        np.testing.assert_array_equal(got, np.column_stack([eitf(c, **options) for c in x.T]))
        np.testing.assert_array_equal(channels_denoiser("eitf", **options)(x), got)
    with pytest.raises(ValueError, match="NaN"):
        eitf_channels(np.where(np.arange(300)[:, None] == 250, np.nan, x))
    with pytest.raises(ValueError, match="constant"):
        eitf_channels(np.column_stack([x[:, 0], np.full(300, 2.0)]))
