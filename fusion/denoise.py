"""De-noisers in front of the INS, chosen by name: the EITF and the baselines of the paper's section 6.2.

- ``none``: the input unchanged.
- ``wavelet``: db4 decomposition, per-level soft thresholds chosen by Stein's unbiased risk estimate
  (SURE, MATLAB's ``rigrsure``) with one noise level from the finest details (white-noise model).
- ``emd-pr``: EMD partial reconstruction, the first ``EMD_PR_DROP`` IMFs dropped.
- ``emd-st``: soft thresholding of every IMF with the wavelet filter's threshold rule (SURE, one noise
  level from IMF 1), residue kept.
- ``eitf``: the paper's filter, ``fusion.eitf.eitf``.

Each works on one window of one channel, in the input's units.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import pywt
from numpy.typing import ArrayLike, NDArray

from fusion import eitf as _eitf
from fusion.emd import as_signal, emd

WAVELET = "db4"
EMD_PR_DROP = 2  # IMFs 1-2 carry mostly noise (the paper's premise for eq. 13)
MAD_TO_SIGMA = _eitf.MAD_TO_SIGMA

Denoiser = Callable[[NDArray[np.float64]], NDArray[np.float64]]
ChannelsDenoiser = Callable[[NDArray[np.float64]], NDArray[np.float64]]  # samples x channels, each alone


def sure_threshold(c: ArrayLike, sigma: float) -> float:
    """Soft threshold minimising Stein's unbiased risk for coefficients ``c`` with noise std ``sigma``.

    The candidates are the coefficients' magnitudes (and zero); risk(t) = n - 2 #{|c| <= t} +
    sum min(c^2, t^2), in units of sigma^2.
    """
    v = np.asarray(c, dtype=np.float64)
    if sigma <= 0.0 or v.size == 0:
        return 0.0
    sq = np.sort((v / sigma) ** 2)
    n = sq.size
    k = np.arange(1, n + 1)
    risk = n - 2.0 * k + np.cumsum(sq) + (n - k) * sq
    best = int(np.argmin(risk))
    t = np.sqrt(sq[best]) if risk[best] < n else 0.0  # t = 0 (keep all) has risk exactly n
    return float(sigma * t)


def wavelet(x: ArrayLike, name: str = WAVELET, level: int | None = None) -> NDArray[np.float64]:
    """Wavelet de-noising: ``name`` DWT to ``level`` (default: the deepest), SURE soft thresholds."""
    a = as_signal(x)
    if level is None:
        level = pywt.dwt_max_level(a.shape[0], pywt.Wavelet(name).dec_len)
    if level < 1:
        return a.copy()
    coeffs = pywt.wavedec(a, name, level=level)
    sigma = float(np.median(np.abs(coeffs[-1]))) / MAD_TO_SIGMA
    kept = [coeffs[0]] + [pywt.threshold(c, sure_threshold(c, sigma), "soft") for c in coeffs[1:]]
    return pywt.waverec(kept, name)[: a.shape[0]]


def emd_pr(x: ArrayLike, drop: int = EMD_PR_DROP) -> NDArray[np.float64]:
    """EMD partial reconstruction: the sum of all IMFs but the first ``drop``, plus the residue."""
    parts = emd(x)
    return parts[min(drop, parts.shape[0] - 1) :].sum(axis=0)


def emd_st(x: ArrayLike) -> NDArray[np.float64]:
    """EMD soft thresholding: each IMF soft-thresholded at its SURE threshold, the residue kept.

    The noise level is the robust one of IMF 1 for every IMF, as the wavelet filter takes one level
    from its finest details: the white-noise model the paper criticises.
    """
    parts = emd(x)
    imfs, out = parts[:-1], parts[-1].copy()
    if imfs.shape[0] == 0:
        return out
    sigma = float(np.median(np.abs(imfs[0]))) / MAD_TO_SIGMA
    for d in imfs:
        out += pywt.threshold(d, sure_threshold(d, sigma), "soft")
    return out


def _none(x: NDArray[np.float64]) -> NDArray[np.float64]:
    return x.copy()


DENOISERS: dict[str, Denoiser] = {
    "none": _none,
    "wavelet": wavelet,
    "emd-pr": emd_pr,
    "emd-st": emd_st,
    "eitf": _eitf.eitf,
}
# Methods with a form that takes all channels of a window in one call (the same numbers, less overhead).
CHANNEL_DENOISERS: dict[str, ChannelsDenoiser] = {
    "eitf": _eitf.eitf_channels,
}


def denoiser(method: str, **options: float) -> Denoiser:
    """The de-noising function called ``method`` (one of ``DENOISERS``), ``options`` bound to it.

    For example ``denoiser("eitf", h=0.6)`` fixes the Hurst parameter, ``denoiser("emd-pr", drop=3)``.
    """
    try:
        fn = DENOISERS[method]
    except KeyError:
        names = ", ".join(DENOISERS)
        raise ValueError(f"unknown de-noising method {method!r}; choose one of {names}") from None
    return functools.partial(fn, **options) if options else fn


def denoise(x: ArrayLike, method: str = "eitf", **options: float) -> NDArray[np.float64]:
    """``x`` (1-D) de-noised as one window by ``method``; an array of the same length."""
    return denoiser(method, **options)(as_signal(x))


def _each_column(fn: Denoiser, block: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.empty_like(block)
    for c in range(block.shape[1]):
        out[:, c] = fn(np.ascontiguousarray(block[:, c]))
    return out


def channels_denoiser(method: str, **options: float) -> ChannelsDenoiser:
    """``denoiser(method, **options)`` applied to each column of a samples x channels window alone."""
    fn = denoiser(method, **options)
    many = CHANNEL_DENOISERS.get(method)
    if many is None:
        return functools.partial(_each_column, fn)
    return functools.partial(many, **options) if options else many
