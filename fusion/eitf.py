"""EITF: the EMD interval-threshold filter of the paper's section 4.3, on one window of one channel.

Steps (the paper's six, the sixth being the sliding window of ``fusion.sliding``):

1. Hurst parameter H of the window by the aggregated-variance method (eqs. 9-12), ``hurst``.
2. EMD of the window into IMFs d_1..d_l and a residue, ``fusion.emd.emd``.
3. Level-dependent thresholds from the fGn variance relation (eqs. 13-16), ``thresholds``.
4. Interval thresholding of every IMF (eqs. 17-18), ``interval_threshold``.
5. Reconstruction: thresholded IMFs plus the untouched residue.

The filter works in the units of its input (rad/s, m/s^2, ...); it assumes uniform sampling.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusion import _eitf_kernels, _emd_kernels
from fusion import emd as _emd
from fusion.emd import as_signal

MIN_BLOCKS = 64  # aggregation stops when fewer points than this are left (the paper's step 4)
MAD_TO_SIGMA = 0.6745  # median |d| of a zero-mean Gaussian is 0.6745 sigma (eq. 13)
CONSTANT_MESSAGE = "signal is constant at some aggregation level: no Hurst parameter"


def aggregated_std(x: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Block sizes s, standard deviations sigma_s (eq. 9, 1/N) and point counts of the paper's steps 1-4.

    Each round averages neighbouring pairs (eq. 10; an odd last point is dropped) and doubles s
    (eq. 11), until fewer than 64 points remain.
    """
    a = as_signal(x)
    room = max(a.shape[0], 1).bit_length()  # levels at most: the point count halves each time
    sizes, stds, counts = np.empty(room), np.empty(room), np.empty(room)
    levels = _eitf_kernels.aggregated_std(a, MIN_BLOCKS, sizes, stds, counts)
    return sizes[:levels], stds[:levels], counts[:levels].astype(np.int64)


def hurst(x: ArrayLike, corrected: bool = False) -> float:
    """Hurst parameter of ``x`` by the aggregated-variance method, the paper's steps 1-5 and eq. (12).

    The slope of log10(s * sigma_s) against log10(s). Needs at least 128 samples (two points to fit).
    As written in the paper, sigma_s is taken about the sample mean, which hides part of the variance of
    long-memory noise at coarse s: on 4096 samples of fGn the estimate is low by about 0.01 at H = 0.7
    and 0.045 at H = 0.9 (measured over 200 realisations). ``corrected=True`` divides each sigma_s by its
    expected shrinkage for fGn, sqrt(1 - n_s^(2H - 2)) with n_s points at that level, and refits with the
    new H a few times; this removes the bias (within 0.005 for H = 0.3-0.9) at the cost of more scatter.
    """
    a = as_signal(x)
    if a.shape[0] < 2 * MIN_BLOCKS:
        need = 2 * MIN_BLOCKS
        raise ValueError(f"the aggregated-variance method needs >= {need} samples, got {a.shape[0]}")
    h = float(_eitf_kernels.hurst(a, MIN_BLOCKS, corrected))
    if np.isnan(h):
        raise ValueError(CONSTANT_MESSAGE)
    return h


def rho(h: float) -> float:
    """The fGn IMF variance ratio rho_H of eq. (14) (Flandrin, Rilling and Goncalves 2004)."""
    return float(_eitf_kernels.rho(h))


def imf_variances(imfs: ArrayLike, h: float) -> NDArray[np.float64]:
    """Noise variance of each IMF (rows of ``imfs``, no residue), in input units squared.

    IMF 1 and 2 by the robust estimate of eq. (13), (median |d_M| / 0.6745)^2; IMF M > 2 from the fGn
    relation of eqs. (14)-(15), V_M = rho_H^((2H - 2)(M - 1)) V_1.
    """
    d = np.ascontiguousarray(np.atleast_2d(np.asarray(imfs, dtype=np.float64)))
    count = d.shape[0] if d.size else 0
    v = np.empty(count)
    _eitf_kernels.imf_variances(d, count, float(h), MAD_TO_SIGMA, v)
    return v


def thresholds(imfs: ArrayLike, h: float) -> NDArray[np.float64]:
    """Level-dependent thresholds Th_M = sqrt(V_M 2 ln N) of eq. (16), N the window length.

    Eq. (16) as printed puts V_1 under the root for both M = 1 and M = 2, which contradicts its own
    first member sqrt(V_M 2 ln N) and eq. (13), which estimates V_2 separately; this follows the first
    member, so Th_2 uses V_2 of eq. (13). For M > 2 both readings agree: rho_H^((H-1)(M-1)) Th_1.
    """
    d = np.atleast_2d(np.asarray(imfs, dtype=np.float64))
    return np.sqrt(imf_variances(d, h) * 2.0 * np.log(d.shape[1]))


def shrink(d: ArrayLike, th: float) -> NDArray[np.float64]:
    """The thresholding function of eq. (17) applied to each sample of ``d``.

    Zero for |d| < Th; beyond, sign(d) Th (a + tanh(a / 2)) with a = (|d| - Th) / Th, which rises from
    zero at |d| = Th and approaches d for |d| >> Th (less bias than soft thresholding).
    """
    v = np.asarray(d, dtype=np.float64)
    if th <= 0.0:
        return v.copy()
    a = (np.abs(v) - th) / th
    return np.where(a > 0.0, np.sign(v) * th * (a + np.tanh(0.5 * a)), 0.0)


def interval_threshold(d: ArrayLike, th: float) -> NDArray[np.float64]:
    """Interval thresholding of one IMF (eq. 18): each zero-crossing interval is kept or zeroed whole.

    An interval is a run of samples of one sign between two zero crossings (the window's ends close the
    first and last runs). Eq. (18) is garbled in the paper's layout and, read literally (eq. 17's
    formula applied to every sample of a kept interval), would throw the small samples next to the zero
    crossings to about -1.46 Th, the very discontinuity the interval scheme exists to avoid. So this
    follows eq. (17) within each interval through its extremum e: |e| < Th zeroes the interval, else the
    whole interval is scaled by g(e) / e, g being eq. (17). The extremum lands exactly on g(e) and the
    interval still starts and ends at zero.
    """
    return _emd_kernels.interval_shrink(as_signal(d), float(th))


def eitf(x: ArrayLike, h: float | None = None, corrected_hurst: bool = False) -> NDArray[np.float64]:
    """De-noise one window ``x`` with the EITF (steps 1-5 above); returns an array like ``x``.

    ``h`` fixes the Hurst parameter instead of estimating it from the window (step 1), e.g. from a
    standstill. Mind that step 1 as the paper has it measures the whole window, motion included: a window
    dominated by smooth motion reads H near 1, the thresholds then hardly fall with the IMF order, and
    the motion's IMFs are cut like noise (see benchmarks/denoise_quality.py). Windows shorter than 128
    samples, too short for the aggregated-variance method, take H = 0.5 (white noise).
    """
    return eitf_channels(as_signal(x)[:, None], h, corrected_hurst)[:, 0]


def eitf_channels(x: ArrayLike, h: float | None = None, corrected_hurst: bool = False) -> NDArray[np.float64]:
    """Each column of ``x`` (samples x channels) de-noised as one window by ``eitf``, in one compiled call
    (the live path's six channels per window); returns an array of the same shape."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"expected samples x channels, got an array of shape {a.shape}")
    out = np.empty_like(a)
    status = _eitf_kernels.eitf_columns(
        a, out, np.nan if h is None else float(h), corrected_hurst, MIN_BLOCKS, MAD_TO_SIGMA,
        _emd.SD_THRESH, _emd.MAX_ITERS, _emd.ENERGY_THRESH, _emd.SIFT_THRESH, _emd.MIRRORED,
    )
    if status == _eitf_kernels.NOT_FINITE:
        raise ValueError("signal contains NaN or infinite samples")
    if status == _eitf_kernels.CONSTANT:
        raise ValueError(CONSTANT_MESSAGE)
    return out


def denoise(x: ArrayLike, method: str = "eitf", **options: float) -> NDArray[np.float64]:
    """De-noise a whole 1-D signal as one window with the method of that name (``fusion.denoise``)."""
    from fusion.denoise import denoise as by_name  # fusion.denoise builds on this module

    return by_name(x, method, **options)
