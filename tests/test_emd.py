"""fusion.emd: exact reconstruction, the kernels against plain Python and SciPy, and the reference libraries.

References: PyEMD (PyPI ``EMD-signal``) implements the same Rilling boundary and not-a-knot envelopes, so
with the same number of sifting passes it must give the same IMFs to rounding. ``emd`` (Quinn et al.)
uses the same stopping rules as this module; its right-edge padding differs from Rilling's in two of
the four cases, so its IMFs are close, not equal.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline
from scipy.signal import argrelextrema

from fusion import _emd_kernels
from fusion._twin_kernels import interpreted
from fusion.emd import emd

N = 1024
T = np.arange(N) / N
STANDARD = {
    "two tones": np.sin(2 * np.pi * 8 * T) + 0.5 * np.sin(2 * np.pi * 60 * T),
    "three tones": np.sin(2 * np.pi * 5 * T) + 0.5 * np.sin(2 * np.pi * 40 * T)
    + 0.2 * np.sin(2 * np.pi * 160 * T + 0.3),
    "am-fm + trend": (1 + 0.3 * np.cos(2 * np.pi * 3 * T))
    * np.sin(2 * np.pi * (50 * T + 2 * np.sin(2 * np.pi * 2 * T)))
    + np.sin(2 * np.pi * 4 * T)
    + 2 * T,
    "chirp + tone": np.sin(2 * np.pi * (10 * T + 40 * T**2)) + 0.8 * np.sin(2 * np.pi * 3 * T),
    "quadratic chirp + trend": np.cos(22 * np.pi * T**2) + 6 * T**2,
}


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


signals = st.builds(
    lambda n, seed, kind: _make(n, seed, kind),
    st.integers(8, 600),
    st.integers(0, 2**31),
    st.sampled_from(["noise", "walk", "tones", "quantised"]),
)


def _make(n: int, seed: int, kind: str) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "noise":
        return rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3)
    if kind == "walk":
        return np.cumsum(rng.standard_normal(n))
    if kind == "tones":
        t = np.arange(n)
        return sum(rng.uniform(0.1, 2) * np.sin(2 * np.pi * rng.uniform(0.002, 0.4) * t + rng.uniform(0, 6))
                   for _ in range(3))
    return np.round(np.cumsum(rng.standard_normal(n)) * 2) / 2  # plateaus, like a coarse sensor LSB


@settings(max_examples=60, deadline=None)
@given(signals)
def test_imfs_and_residue_add_back_to_the_input(x):
    parts = emd(x)
    assert parts.shape[1] == x.shape[0]
    np.testing.assert_allclose(parts.sum(axis=0), x, rtol=0, atol=1e-10 * max(1.0, np.abs(x).max()))


def test_signals_without_oscillation_are_their_own_residue():
    for x in (np.full(50, 3.0), np.linspace(-1, 4, 50), np.linspace(0, 1, 50) ** 2):
        parts = emd(x)
        assert parts.shape == (1, 50)
        np.testing.assert_array_equal(parts[0], x)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="1-D"):
        emd(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="NaN"):
        emd(np.array([0.0, 1.0, np.nan, 1.0]))


def test_two_tones_separate_into_two_imfs():
    x = STANDARD["two tones"]
    parts = emd(x)
    inner = slice(N // 8, N - N // 8)  # away from the window edges
    assert rms(parts[0][inner] - 0.5 * np.sin(2 * np.pi * 60 * T)[inner]) < 0.01
    assert rms(parts[1][inner] - np.sin(2 * np.pi * 8 * T)[inner]) < 0.2


@settings(max_examples=40, deadline=None)
@given(signals)
def test_extrema_match_scipy_on_strict_extrema(x):
    x = x + np.arange(x.shape[0]) * 1e-9 * (np.abs(x).max() + 1)  # break plateaus: scipy ignores them
    imax = np.empty(x.shape[0], dtype=np.int64)
    imin = np.empty(x.shape[0], dtype=np.int64)
    nmax, nmin = _emd_kernels.find_extrema(x, imax, imin)
    np.testing.assert_array_equal(imax[:nmax], argrelextrema(x, np.greater)[0])
    np.testing.assert_array_equal(imin[:nmin], argrelextrema(x, np.less)[0])


def test_flat_tops_count_once_at_their_middle():
    x = np.array([0.0, 1, 1, 1, 0, 0, 2, 2, 3, 3, 3, 3, 1, 1, 1])
    imax = np.empty(x.shape[0], dtype=np.int64)
    imin = np.empty(x.shape[0], dtype=np.int64)
    nmax, nmin = _emd_kernels.find_extrema(x, imax, imin)
    assert list(imax[:nmax]) == [2, 9]  # runs 1..3 and 8..11; 6..7 is a step, not a peak
    assert list(imin[:nmin]) == [4]  # run 4..5; the run reaching the end is not an extremum


@settings(max_examples=60, deadline=None)
@given(signals)
def test_the_branch_free_extrema_pass_agrees_with_the_plateau_walk(x):
    """find_extrema takes a branch-free pass when no neighbours are equal; both ways, the same extrema."""
    for y in (x, x + np.arange(x.shape[0]) * 1e-9 * (np.abs(x).max() + 1)):  # with and without plateaus
        imax = np.empty(y.shape[0], dtype=np.int64)
        imin = np.empty(y.shape[0], dtype=np.int64)
        nmax, nmin = _emd_kernels.find_extrema(y, imax, imin)
        jmax = np.empty(y.shape[0], dtype=np.int64)
        jmin = np.empty(y.shape[0], dtype=np.int64)
        kmax, kmin = _emd_kernels._find_extrema_flat(y, jmax, jmin)
        np.testing.assert_array_equal(imax[:nmax], jmax[:kmax])
        np.testing.assert_array_equal(imin[:nmin], jmin[:kmin])


@settings(max_examples=60, deadline=None)
@given(signals)
def test_a_sifting_pass_subtracts_the_mean_of_the_two_envelopes_to_the_bit(x):
    """sift_pass solves both envelopes interleaved and folds the mean into the update of h; the result
    must be exactly that of the two splines taken one at a time."""
    n = x.shape[0]
    imax = np.empty(n, dtype=np.int64)
    imin = np.empty(n, dtype=np.int64)
    nmax, nmin = _emd_kernels.find_extrema(x, imax, imin)
    if nmax < 2 or nmin < 2:
        return
    tmax, vmax, tmin, vmin = _emd_kernels.mirror_extrema(x, imax[:nmax], imin[:nmin], 2)
    upper = np.empty(n)
    lower = np.empty(n)
    _emd_kernels.spline_on_grid(tmax, vmax, upper)
    _emd_kernels.spline_on_grid(tmin, vmin, lower)
    mean = 0.5 * (upper + lower)
    expected = x - mean
    cap = n + 6
    h = x.copy()
    num, den = _emd_kernels.sift_pass(
        h, nmax, nmin, imax, imin, 2, np.empty((4, 3), dtype=np.int64), np.empty(cap), np.empty(cap),
        np.empty(cap), np.empty(cap), np.empty((5, cap)), np.empty((5, cap)), np.empty(n + 3),
    )
    np.testing.assert_array_equal(h, expected)
    assert num == sum(float(m) * float(m) for m in mean)  # summed in sample order, as the stop rule did
    assert den == sum(float(v) * float(v) for v in expected)


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 40), st.integers(0, 2**31))
def test_spline_is_scipys_not_a_knot_spline(m, seed):
    rng = np.random.default_rng(seed)
    n = 100
    inner = np.sort(rng.choice(np.arange(1, n - 1), size=max(m - 2, 0), replace=False))
    tk = np.concatenate(([-rng.integers(0, 9)], inner, [n - 1 + rng.integers(0, 9)])).astype(float)
    yk = rng.standard_normal(tk.shape[0])
    out = np.empty(n)
    _emd_kernels.spline_on_grid(tk, yk, out)
    grid = np.arange(n)
    expected = np.interp(grid, tk, yk) if tk.shape[0] == 2 else CubicSpline(tk, yk)(grid)
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(signals)
def test_padding_is_pyemds_rilling_padding(x):
    pyemd = pytest.importorskip("PyEMD", reason="PyEMD (EMD-signal) not installed")
    imax = np.empty(x.shape[0], dtype=np.int64)
    imin = np.empty(x.shape[0], dtype=np.int64)
    nmax, nmin = _emd_kernels.find_extrema(x, imax, imin)
    if nmax < 2 or nmin < 2:
        return
    tmax, vmax, tmin, vmin = _emd_kernels.mirror_extrema(x, imax[:nmax], imin[:nmin], 2)
    grid = np.arange(x.shape[0], dtype=np.float64)
    ref_max, ref_min = pyemd.EMD().prepare_points_simple(grid, x, imax[:nmax], None, imin[:nmin], None)
    np.testing.assert_array_equal(tmax, ref_max[0])
    np.testing.assert_array_equal(vmax, ref_max[1])
    np.testing.assert_array_equal(tmin, ref_min[0])
    np.testing.assert_array_equal(vmin, ref_min[1])
    assert tmax[0] <= 0 and tmin[0] <= 0 and tmax[-1] >= grid[-1] and tmin[-1] >= grid[-1]


@pytest.mark.parametrize("name", STANDARD)
def test_same_imfs_as_pyemd_with_the_same_sifting(name):
    pyemd = pytest.importorskip("PyEMD", reason="PyEMD (EMD-signal) not installed")
    x = STANDARD[name]
    mine = emd(x, sd_thresh=0.0, max_iters=8)  # sd_thresh 0: exactly max_iters passes per IMF
    ref = pyemd.EMD(FIXE=8).emd(x)
    assert mine.shape == ref.shape
    np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-9 * rms(x))


@pytest.mark.parametrize("name", STANDARD)
def test_close_to_the_emd_package_with_its_defaults(name):
    emd_pkg = pytest.importorskip("emd", reason="emd package not installed")
    x = STANDARD[name]
    mine = emd(x)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # emd 0.8.1 warns from inside its own energy test
        ref = emd_pkg.sift.sift(x).T
    assert mine.shape == ref.shape
    assert rms(mine[0] - ref[0]) < 0.01 * rms(x)
    for k in range(mine.shape[0]):
        assert rms(mine[k] - ref[k]) < 0.25 * rms(x), k


def test_mirrored_envelopes_enclose_a_tone_to_its_ends():
    x = np.sin(2 * np.pi * np.arange(300) / 25.0)
    imax = np.empty(300, dtype=np.int64)
    imin = np.empty(300, dtype=np.int64)
    nmax, nmin = _emd_kernels.find_extrema(x, imax, imin)
    tmax, vmax, tmin, vmin = _emd_kernels.mirror_extrema(x, imax[:nmax], imin[:nmin], 2)
    upper = np.empty(300)
    lower = np.empty(300)
    _emd_kernels.spline_on_grid(tmax, vmax, upper)
    _emd_kernels.spline_on_grid(tmin, vmin, lower)
    np.testing.assert_allclose(upper, 1.0, atol=2e-3)
    np.testing.assert_allclose(lower, -1.0, atol=2e-3)


def test_compiled_kernels_equal_plain_python(tmp_path):
    """The whole EMD and EITF run once with NUMBA_DISABLE_JIT=1, as plain Python, on small inputs."""
    rng = np.random.default_rng(7)
    x = np.cumsum(rng.standard_normal(160)) + np.sin(np.arange(160) * 0.9)
    np.save(tmp_path / "x.npy", x)
    script = (
        "import sys, numpy as np\n"
        "from fusion.emd import emd\n"
        "from fusion.eitf import eitf\n"
        "x = np.load(sys.argv[1] + '/x.npy')\n"
        "np.save(sys.argv[1] + '/emd.npy', emd(x))\n"
        "np.save(sys.argv[1] + '/eitf.npy', eitf(x))\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    subprocess.run([sys.executable, "-c", script, str(tmp_path)], check=True, env=env, timeout=120)
    from fusion.eitf import eitf

    np.testing.assert_allclose(np.load(tmp_path / "emd.npy"), emd(x), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.load(tmp_path / "eitf.npy"), eitf(x), rtol=0, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 300), st.integers(0, 2**31), st.sampled_from(["noise", "ties", "constant", "ranks"]))
def test_the_eitf_median_of_abs_is_numpys_to_the_bit(n, seed, kind):
    """The EITF's noise level (eq. 13) takes median |IMF| by its own branch-free quickselect."""
    from fusion._eitf_kernels import median_abs

    rng = np.random.default_rng(seed)
    d = {
        "noise": lambda: rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3),
        "ties": lambda: np.round(rng.standard_normal(n) * 2) / 2,  # many equal |d|, the pivot among them
        "constant": lambda: np.full(n, rng.standard_normal()),
        "ranks": lambda: rng.permutation(n) - n / 2.0,  # distinct |d| but pairs of equal magnitude
    }[kind]()
    assert median_abs(d, np.empty(n), np.empty(n)) == np.median(np.abs(d))


TWIN = interpreted(_emd_kernels.__name__)


@settings(max_examples=25, deadline=None)
@given(signals)
def test_compiled_emd_is_its_plain_python_twin_to_the_bit(x):
    """No fast-math in the kernels: the compiled EMD (vectorised loops, interleaved solves) adds and
    divides in exactly the order the plain Python does, so the IMFs are the same to the last bit."""
    args = (0, 0.1, 1000, 50.0, 1e-8, 2)
    np.testing.assert_array_equal(_emd_kernels.emd(x, *args), TWIN.emd(x, *args))
