"""Gaussian kernel sums behind ``fusion.lssvm`` and ``fusion.rbf`` (private: call those modules instead).

All take rows already standardised and the factor ``inv_s2 = 1 / s^2`` of K(a, b) = exp(-||a - b||^2 / s^2).
Each numba kernel (``cache=True``) has a numpy twin, ``*_np``, that the tests hold it to. Which one a caller
uses is what ``benchmarks/lssvm_speed.py`` measured: numba for the one-sample prediction (no temporaries,
one pass over the training rows) and for the symmetric distance matrix (exact differences, half the pairs,
no cancellation as in ||a||^2 + ||b||^2 - 2 a.b).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.spatial.distance import cdist


@njit(cache=True, fastmath=True)
def sq_dists(z):
    """Symmetric matrix of squared distances between the rows of ``z`` (n x d); zero diagonal."""
    n, d = z.shape
    out = np.empty((n, n))
    for i in range(n):
        out[i, i] = 0.0
        for j in range(i + 1, n):
            acc = 0.0
            for k in range(d):
                diff = z[i, k] - z[j, k]
                acc += diff * diff
            out[i, j] = acc
            out[j, i] = acc
    return out


def sq_dists_np(z: NDArray[np.float64]) -> NDArray[np.float64]:
    """numpy twin of ``sq_dists``."""
    return cdist(z, z, "sqeuclidean")


@njit(cache=True, fastmath=True)
def kernel_sum(q, z, coef, inv_s2):
    """sum_i coef[i, :] * exp(-||q[k] - z[i]||^2 inv_s2) for each query row k: (m x d), (n x d), (n x c)."""
    m, d = q.shape
    n, c = coef.shape
    out = np.zeros((m, c))
    for k in range(m):
        for i in range(n):
            acc = 0.0
            for j in range(d):
                diff = q[k, j] - z[i, j]
                acc += diff * diff
            w = np.exp(-acc * inv_s2)
            for o in range(c):
                out[k, o] += w * coef[i, o]
    return out


def kernel_sum_np(
    q: NDArray[np.float64], z: NDArray[np.float64], coef: NDArray[np.float64], inv_s2: float
) -> NDArray[np.float64]:
    """numpy twin of ``kernel_sum``."""
    return np.exp(-cdist(q, z, "sqeuclidean") * inv_s2) @ coef


@njit(cache=True)
def free_run(x, q, mean, scale, z, coef, inv_s2, bias, low, high):
    """The hybrid's prediction mode over one window's rows ``x`` (n x d) for a model that is one Gaussian
    kernel expansion: for each row its first 3 q columns replaced by the outputs of the rows before it
    (newest first, zero before the start), standardised by ``mean`` and ``scale``, ``kernel_sum`` over
    ``z`` and ``coef`` plus ``bias``, clipped to [``low``, ``high``]. (n x 3). Not fastmath: the
    standardising and the clip are the very operations numpy runs on one row; the sum is ``kernel_sum``."""
    n, d = x.shape
    y = np.zeros((n, 3))
    zq = np.empty((1, d))
    for k in range(n):
        lags = min(k, q)
        for j in range(d):
            v = x[k, j]
            if j < 3 * q:
                lag = j // 3 + 1
                v = y[k - lag, j % 3] if lag <= lags else 0.0
            zq[0, j] = (v - mean[j]) / scale[j]
        s = kernel_sum(zq, z, coef, inv_s2)
        for o in range(3):
            v = s[0, o] + bias[o]
            if v < low[o]:
                v = low[o]
            if v > high[o]:
                v = high[o]
            y[k, o] = v
    return y
