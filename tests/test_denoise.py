"""fusion.denoise baselines and selection by name; fusion.sliding streaming against its batch form."""

from __future__ import annotations

import numpy as np
import pytest
import pywt
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion import eitf
from fusion.denoise import DENOISERS, denoise, denoiser, emd_pr, emd_st, sure_threshold, wavelet
from fusion.emd import emd
from fusion.sliding import SlidingDenoiser, denoise_windows

RNG = np.random.default_rng(2024)
T = np.arange(1024) / 100.0
CLEAN = 0.5 * np.sin(2 * np.pi * 0.25 * T) + 0.2 * np.sin(2 * np.pi * 1.3 * T)
NOISY = CLEAN + 0.1 * RNG.standard_normal(T.shape[0])


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def test_every_name_selects_a_denoiser_of_the_same_length():
    assert set(DENOISERS) == {"none", "wavelet", "emd-pr", "emd-st", "eitf"}
    for name in DENOISERS:
        out = eitf.denoise(NOISY, name)
        assert out.shape == NOISY.shape and np.all(np.isfinite(out)), name
    np.testing.assert_array_equal(denoise(NOISY, "none"), NOISY)
    np.testing.assert_array_equal(eitf.denoise(NOISY), eitf.eitf(NOISY))
    with pytest.raises(ValueError, match="none, wavelet, emd-pr, emd-st, eitf"):
        denoiser("kalman")


@pytest.mark.parametrize("name", ["wavelet", "emd-pr", "emd-st"])
def test_each_baseline_removes_white_noise_from_a_smooth_signal(name):
    assert rms(denoise(NOISY, name) - CLEAN) < 0.8 * rms(NOISY - CLEAN)


def test_eitf_removes_white_noise_given_the_noises_h():
    # With H of the window itself (about 0.98 here, motion dominated) it does not: see fusion.eitf.eitf.
    assert rms(denoise(NOISY, "eitf", h=0.5) - CLEAN) < 0.8 * rms(NOISY - CLEAN)
    np.testing.assert_array_equal(denoise(NOISY, "eitf", h=0.5), eitf.eitf(NOISY, h=0.5))


def test_sure_threshold_hand_computed():
    # sorted squares 0.01, 0.04, 9, 16; risk(k) = 4 - 2k + cumsum + (4 - k) sq = 2.04, 0.13, 10.05, 21.05
    assert sure_threshold([3.0, 0.1, -0.2, 4.0], 1.0) == pytest.approx(0.2)
    assert sure_threshold([30.0, -20.0, 25.0], 1.0) == 0.0  # all signal: keep everything
    assert sure_threshold([0.6, -0.4], 2.0) == pytest.approx(2.0 * 0.3)


def sure_risk(c: np.ndarray, t: float) -> float:
    return c.size - 2.0 * np.sum(np.abs(c) <= t) + np.sum(np.minimum(c**2, t**2))


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 200), st.integers(0, 2**31), st.floats(0.1, 10.0))
def test_sure_threshold_minimises_the_risk(n, seed, scale):
    c = np.random.default_rng(seed).standard_normal(n) * scale
    t = sure_threshold(c, 1.0)
    grid = np.linspace(0.0, np.abs(c).max() * 1.1, 400)
    assert sure_risk(c, t) <= min(sure_risk(c, g) for g in grid) + 1e-9


def test_wavelet_is_db4_with_sure_soft_thresholds():
    coeffs = pywt.wavedec(NOISY, "db4", level=pywt.dwt_max_level(1024, 8))
    sigma = np.median(np.abs(coeffs[-1])) / 0.6745
    kept = [coeffs[0]] + [pywt.threshold(c, sure_threshold(c, sigma), "soft") for c in coeffs[1:]]
    np.testing.assert_allclose(wavelet(NOISY), pywt.waverec(kept, "db4")[:1024], atol=1e-12)
    assert rms(wavelet(RNG.standard_normal(1024))) < 0.5


def test_emd_pr_drops_the_first_imfs():
    parts = emd(NOISY)
    np.testing.assert_allclose(emd_pr(NOISY), parts[2:].sum(axis=0), atol=1e-12)
    np.testing.assert_allclose(emd_pr(NOISY, drop=99), parts[-1], atol=1e-12)


def test_emd_st_soft_thresholds_each_imf_at_its_sure_threshold():
    parts = emd(NOISY)
    sigma = np.median(np.abs(parts[0])) / 0.6745
    expected = parts[-1] + sum(pywt.threshold(d, sure_threshold(d, sigma), "soft") for d in parts[:-1])
    np.testing.assert_allclose(emd_st(NOISY), expected, atol=1e-12)


SIGNAL6 = np.column_stack([np.roll(NOISY, 37 * k)[:400] * (k + 1) for k in range(6)])
GEOMETRY = {"window": 128, "hop": 16, "guard": 8}


def test_batch_windows_are_the_per_window_denoiser():
    x = SIGNAL6[:, 0]
    w, hop, g = 128, 16, 8
    expected = np.empty(400)
    expected[: w - g] = eitf.denoise(x[:w])[: w - g]
    done, start = w - g, hop
    while start + w <= 400:
        expected[done : done + hop] = eitf.denoise(x[start : start + w])[w - g - hop : w - g]
        done, start = done + hop, start + hop
    expected[done:] = eitf.denoise(x[400 - w :])[w - (400 - done) :]
    np.testing.assert_array_equal(denoise_windows(x, "eitf", **GEOMETRY), expected)


@settings(max_examples=15, deadline=None)
@given(st.lists(st.integers(0, 90), min_size=1, max_size=40), st.sampled_from(["eitf", "wavelet"]))
def test_streaming_equals_batch_for_any_block_sizes(sizes, method):
    total = min(sum(sizes), 400)
    stream = SlidingDenoiser(channels=6, method=method, **GEOMETRY)
    out, fed = [], 0
    for size in sizes:
        block = SIGNAL6[fed : min(fed + size, total)]
        fed += block.shape[0]
        got = stream.push(block)
        out.append(got)
        assert got.shape[1] == 6
        if stream.received >= GEOMETRY["window"]:  # the stated latency holds once the window is full
            assert stream.received - stream.latency <= stream.emitted <= stream.received - GEOMETRY["guard"]
        else:
            assert stream.emitted == 0
    out.append(stream.flush())
    result = np.concatenate(out)
    assert result.shape == (total, 6) and stream.emitted == total
    if total:
        np.testing.assert_array_equal(result, denoise_windows(SIGNAL6[:total], method, **GEOMETRY))


def test_channels_are_independent():
    both = denoise_windows(SIGNAL6[:, :2], "eitf", **GEOMETRY)
    np.testing.assert_array_equal(both[:, 1], denoise_windows(SIGNAL6[:, 1], "eitf", **GEOMETRY))


def test_bad_geometry_and_shapes_are_refused():
    with pytest.raises(ValueError, match="window >= guard \\+ hop"):
        SlidingDenoiser(window=16, hop=16, guard=1)
    with pytest.raises(ValueError, match="2 channels"):
        SlidingDenoiser(channels=2).push(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="unknown"):
        SlidingDenoiser(method="median")
