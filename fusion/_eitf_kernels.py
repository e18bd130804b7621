"""numba kernels behind ``fusion.eitf`` (private: call the numpy API instead): the whole EITF of a window.

The live path de-noises six channels of a 256-sample window every 0.16 s; one EMD of such a window costs
about 0.03 ms, and the numpy steps around it (Hurst fit, medians, thresholds, one call per IMF) cost
several times that in interpreter overhead. So all steps of all channels of a window run here in one call.
Every kernel is ``cache=True``; ``fusion._twin_kernels.interpreted`` runs the same code as plain Python.
``eitf_columns`` has ``_emd_kernels.emd_into`` compiled into it, so its cache is refreshed when that file
changes (``drivers.numba_cache``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from drivers.numba_cache import refresh
from fusion import _emd_kernels

FINE = 0
NOT_FINITE = 1  # a channel holds NaN or infinite samples
CONSTANT = 2  # a channel is constant at some aggregation level: no Hurst parameter


@njit(cache=True)
def aggregated_std(x, min_blocks, sizes, stds, counts):
    """The aggregated-variance levels of ``x`` (steps 1-4) into ``sizes``, ``stds``, ``counts``; returns
    how many. Each level averages neighbouring pairs of the last (an odd last point dropped) and doubles
    the block size, until fewer than ``min_blocks`` points remain; sigma is about the mean, 1/N."""
    a = x.copy()
    n = a.shape[0]
    s = 1
    levels = 0
    while True:
        mean = 0.0
        for i in range(n):
            mean += a[i]
        mean /= n
        var = 0.0
        for i in range(n):
            var += (a[i] - mean) * (a[i] - mean)
        sizes[levels] = s
        stds[levels] = np.sqrt(var / n)
        counts[levels] = n
        levels += 1
        half = n // 2
        for i in range(half):  # in place: a[2i] and a[2i + 1] are never needed again once a[i] is written
            a[i] = 0.5 * (a[2 * i] + a[2 * i + 1])
        n = half
        s *= 2
        if n < min_blocks:
            return levels


@njit(cache=True)
def _slope(u, v):
    """Least-squares slope of ``v`` against ``u``."""
    mu = np.mean(u)
    mv = np.mean(v)
    num = 0.0
    den = 0.0
    for k in range(u.shape[0]):
        num += (u[k] - mu) * (v[k] - mv)
        den += (u[k] - mu) * (u[k] - mu)
    return num / den


@njit(cache=True)
def hurst(x, min_blocks, corrected):
    """Hurst parameter of ``x`` by the aggregated-variance method (``fusion.eitf.hurst``); NaN when a level
    is constant. ``x`` needs at least 2 ``min_blocks`` samples."""
    room = 1
    while (x.shape[0] >> room) >= min_blocks:
        room += 1
    sizes = np.empty(room)
    stds = np.empty(room)
    counts = np.empty(room)
    levels = aggregated_std(x, min_blocks, sizes, stds, counts)
    log_s = np.empty(levels)
    log_spread = np.empty(levels)
    for k in range(levels):
        if not stds[k] > 0.0:
            return np.nan
        log_s[k] = np.log10(sizes[k])
        log_spread[k] = np.log10(sizes[k] * stds[k])
    h = _slope(log_s, log_spread)
    if corrected:
        y = np.empty(levels)
        for _ in range(6):
            for k in range(levels):
                y[k] = log_spread[k] - np.log10(np.sqrt(1.0 - counts[k] ** (2.0 * min(h, 0.99) - 2.0)))
            h = _slope(log_s, y)
    return h


@njit(cache=True)
def rho(h):
    """The fGn IMF variance ratio rho_H of eq. (14)."""
    return 2.01 + 0.2 * (h - 0.5) + 0.12 * (h - 0.5) ** 2


@njit(cache=True)
def median_abs(d, buf, spare):
    """np.median(np.abs(d)) to the bit, ``buf`` and ``spare`` (as long as ``d``) as scratch; ``d`` not empty.

    Quickselect whose partition has no branches on the data: on a new IMF every comparison is a coin
    toss, and np.median's branching partition mispredicts about every other one (the live path takes
    twelve of these medians per window). The middle two order statistics are exact whatever the
    method, and they are averaged as np.median does.
    """
    n = d.shape[0]
    for i in range(n):
        buf[i] = abs(d[i])
        if np.isnan(buf[i]):
            return np.nan
    k = (n - 1) // 2  # the (lower) middle rank
    src = buf
    dst = spare
    lo = 0
    hi = n
    while True:
        a = src[lo]
        b = src[(lo + hi) // 2]
        c = src[hi - 1]
        pivot = max(min(a, b), min(max(a, b), c))  # the median of the three
        left = lo
        right = hi - 1
        for i in range(lo, hi):  # below the pivot to the front, above it to the back of dst[lo:hi]
            v = src[i]
            dst[left] = v
            dst[right] = v
            left += v < pivot
            right -= v > pivot
        if k < left:
            hi = left
        elif k > right:
            lo = right + 1
        else:  # rank k is among the values equal to the pivot
            break
        src, dst = dst, src
    if n % 2 == 1:
        return pivot
    at_most = 0  # rank k + 1: the pivot again if it occurs often enough, else the next larger value
    above = np.inf
    for i in range(n):
        v = abs(d[i])
        at_most += v <= pivot
        if v > pivot:
            above = min(above, v)
    return (pivot + (pivot if at_most >= k + 2 else above)) / 2


@njit(cache=True)
def imf_variances(imfs, count, h, mad_to_sigma, out):
    """Eqs. (13)-(15) noise variances of rows 0..count-1 of ``imfs`` into ``out`` (``fusion.eitf``)."""
    buf = np.empty(imfs.shape[1])
    spare = np.empty(imfs.shape[1])
    for m in range(min(count, 2)):
        out[m] = (median_abs(imfs[m], buf, spare) / mad_to_sigma) ** 2
    r = rho(h)
    for m in range(2, count):  # m = M - 1
        out[m] = r ** ((2.0 * h - 2.0) * m) * out[0]


@njit(cache=True)
def thresholds(imfs, count, h, mad_to_sigma, out):
    """Eq. (16) thresholds sqrt(V_M 2 ln N) of rows 0..count-1 of ``imfs`` into ``out``."""
    imf_variances(imfs, count, h, mad_to_sigma, out)
    for m in range(count):
        out[m] = np.sqrt(out[m] * 2.0 * np.log(imfs.shape[1]))


@njit(cache=True)
def eitf_columns(x, out, h, corrected, min_blocks, mad_to_sigma, sd_thresh, max_iters, energy_thresh,
                 sift_thresh, nbsym):
    """Every column of ``x`` (samples x channels) de-noised as one window by the EITF, into ``out``.

    ``h`` NaN: estimate each column's Hurst parameter (0.5 below 2 ``min_blocks`` samples). Returns FINE,
    or NOT_FINITE / CONSTANT for the first column that cannot be de-noised (``out`` then incomplete).
    """
    n = x.shape[0]
    col = np.empty(n)
    acc = np.empty(n)
    th = np.empty(n)
    work = _emd_kernels.emd_work(n, nbsym)  # one set of EMD work arrays for every column
    for c in range(x.shape[1]):
        for i in range(n):
            col[i] = x[i, c]
            if not np.isfinite(col[i]):
                return NOT_FINITE
        hc = h
        if np.isnan(h):
            hc = hurst(col, min_blocks, corrected) if n >= 2 * min_blocks else 0.5
            if np.isnan(hc):
                return CONSTANT
        imfs, count = _emd_kernels.emd_into(col, 0, sd_thresh, max_iters, energy_thresh, sift_thresh, nbsym,
                                            work)
        _emd_kernels.residue_into(col, imfs, count, acc)
        if count > 0:
            thresholds(imfs, count, hc, mad_to_sigma, th)
            for m in range(count):
                _emd_kernels.interval_shrink_add(imfs[m], th[m], acc)
        for i in range(n):
            out[i, c] = acc[i]
    return FINE


refresh(globals(), _emd_kernels)
