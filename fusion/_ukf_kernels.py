"""Numba kernels of the unscented filter over the 15-state error model (private; ``fusion.ukf`` is the API).

Sigma points: the symmetric set of 2n + 1 points with alpha = 1, beta = 2, kappa = 0 (lambda = 0: the centre
point has no weight in the mean, 2 in the covariance; the others 1 / 2n each), scaled by the Cholesky
factor of P. Plain numpy twin: ``_twin_kernels``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from fusion import _ins_kernels as ins
from fusion import _kf_kernels as kf
from fusion._cache_kernels import refresh

N = 15
M = 2 * N + 1
W_MEAN0 = 0.0
W_COV0 = 2.0
W = 1.0 / (2 * N)


@njit(cache=True)
def sigma_points(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(2n + 1, n) sigma points of mean ``x`` and covariance ``p``."""
    lo = np.linalg.cholesky(p) * math.sqrt(N)
    pts = np.empty((M, N))
    pts[0] = x
    for i in range(N):
        pts[1 + i] = x + lo[:, i]
        pts[1 + N + i] = x - lo[:, i]
    return pts


@njit(cache=True)
def moments(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean and covariance of transformed points (rows)."""
    mean = W_MEAN0 * pts[0] + W * pts[1:].sum(axis=0)
    d = pts - mean
    cov = W_COV0 * np.outer(d[0], d[0]) + W * (d[1:].T @ d[1:])
    return mean, cov


@njit(cache=True)
def propagate(nav: np.ndarray, x: np.ndarray, p: np.ndarray, samples: np.ndarray, prev: np.ndarray,
              mount: np.ndarray, qc: np.ndarray, tau_a: float, tau_g: float) -> tuple[np.ndarray, float]:
    """One INS epoch, then the unscented time update through the discretised error model; the process
    noise as the KF's (trapezoid of Phi Qc Phi^T and Qc). Returns (mean f^n, dt)."""
    f_lin = nav.copy()
    f_n, dt = ins.propagate(nav, samples, prev, mount)
    fdt = kf.error_dynamics(f_lin, f_n, tau_a, tau_g) * dt
    phi = np.eye(N) + fdt + 0.5 * (fdt @ fdt)
    mean, cov = moments(sigma_points(x, p) @ phi.T)
    q = 0.5 * dt * ((phi * qc) @ phi.T)
    for i in range(N):
        q[i, i] += 0.5 * dt * qc[i]
    x[:] = mean
    p[:, :] = cov + q
    p[:, :] = 0.5 * (p + p.T)
    return f_n, dt


@njit(cache=True)
def correct(x: np.ndarray, p: np.ndarray, pts: np.ndarray, zs: np.ndarray, y: np.ndarray, r: np.ndarray,
            gate: float, gated: int) -> float:
    """Unscented measurement update: sigma points ``pts`` and their predicted measurements ``zs`` (rows),
    innovation ``y`` = z - mean prediction. In place unless the chi-square of the first ``gated``
    innovation components exceeds ``gate`` (as ``_kf_kernels.update``)."""
    zm, pzz = moments(zs)
    pzz += r
    dx = pts - W_MEAN0 * pts[0] - W * pts[1:].sum(axis=0)
    dz = zs - zm
    pxz = W_COV0 * np.outer(dx[0], dz[0]) + W * (dx[1:].T @ dz[1:])
    s_inv = np.linalg.inv(pzz)
    yg = y[:gated]
    chi2 = yg @ np.linalg.solve(pzz[:gated, :gated], yg)
    if chi2 > gate:
        return chi2
    k = pxz @ s_inv
    x += k @ y
    p[:, :] = p - k @ pzz @ k.T
    p[:, :] = 0.5 * (p + p.T)
    return chi2


@njit(cache=True)
def gps_update(x: np.ndarray, p: np.ndarray, nav: np.ndarray, fix: np.ndarray, sigma: np.ndarray,
               gate: float) -> float:
    """GPS position + velocity (``_kf_kernels.gps_update``'s arguments): the error state's first six
    components are what INS - GPS measures."""
    r = kf.gps_noise(nav, sigma)
    pts = sigma_points(x, p)
    zs = pts[:, 0:6].copy()
    zm, _ = moments(zs)
    return correct(x, p, pts, zs, nav[0:6] - fix - zm, r, gate, 3)


@njit(cache=True)
def heading_update(x: np.ndarray, p: np.ndarray, nav: np.ndarray, heading: float, sigma: float,
                   gate: float) -> float:
    """Compass heading (true, rad), nonlinear: each sigma point's psi rotates the computed attitude to its
    true one (C_true = exp([psi x]) C_computed), whose heading the compass would read."""
    c = ins.quat_dcm(nav[6:10])
    hdg = math.atan2(c[0, 0], c[1, 0])
    pts = sigma_points(x, p)
    zs = np.empty((M, 1))
    for i in range(M):
        ct = ins.quat_dcm(ins.quat_mul(ins.rotvec_quat(pts[i, 6:9]), nav[6:10]))
        zs[i, 0] = kf.wrap(hdg - math.atan2(ct[0, 0], ct[1, 0]))
    zm, _ = moments(zs)
    y = np.array([kf.wrap(hdg - heading) - zm[0]])
    return correct(x, p, pts, zs, y, np.array([[sigma * sigma]]), gate, 1)


refresh(globals(), ins, kf)
