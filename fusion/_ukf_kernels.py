"""Numba kernels of the unscented INS/GPS filter (private; ``fusion.ukf`` is the API).

The state is the 15-element error of a nominal navigation state (``_kf_kernels`` order and sign: errors =
INS - true; attitude error psi a rotation vector, the true attitude exp([psi x]) C_computed, as
``_ins_kernels.correct`` applies it). A sigma point chi of the error stands for the navigation state
``correct(nav, chi)``; ``error_of`` is the inverse. Time update (Shin & El-Sheimy's UKF for INS/GPS, with
Crassidis & Markley's USQUE idea of carrying attitude as a three-parameter error about a reference
quaternion): each sigma point's navigation state goes through the full nonlinear strapdown mechanization
(``_ins_kernels.propagate``, the KF's INS), and its error is read back against the propagated nominal
state; so the attitude never needs a quaternion mean or normalisation. Measurement updates evaluate the
nonlinear measurement of each sigma point's navigation state.

Sigma points: the symmetric set of 2n + 1 points with alpha = 1, beta = 2, kappa = 0 (lambda = 0: the centre
point has no weight in the mean, 2 in the covariance; the others 1 / 2n each; all weights positive, so the
covariance stays positive semidefinite), scaled by the Cholesky factor of P (taken of the correlation
matrix: P's diagonal spans 1e-13 rad^2 of latitude to 1 m^2). Plain numpy twin: ``_twin_kernels``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drivers.numba_cache import refresh
from fusion import _ins_kernels as ins
from fusion import _kf_kernels as kf

N = 15
M = 2 * N + 1
W_MEAN0 = 0.0
W_COV0 = 2.0
W = 1.0 / (2 * N)


@njit(cache=True)
def sqrt_cov(p: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of ``p``, computed on its correlation matrix (scale-free), which gets a
    relative 1e-12 jitter on its diagonal if rounding left it not quite positive definite."""
    d = np.sqrt(np.maximum(np.diag(p), 1e-300))
    c = p / np.outer(d, d)
    try:
        lo = np.linalg.cholesky(c)
    except Exception:  # numba's LinAlgError is not a class it can match by name
        lo = np.linalg.cholesky(c + 1e-12 * np.eye(N))
    return lo * d.reshape(N, 1)


@njit(cache=True)
def sigma_points(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(2n + 1, n) sigma points of mean ``x`` and covariance ``p``."""
    lo = sqrt_cov(p) * math.sqrt(N)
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
def quat_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of a unit quaternion (w, x, y, z); the shorter way round."""
    s = 1.0 if q[0] >= 0.0 else -1.0
    w = s * q[0]
    v = s * q[1:4]
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    # angle / sin(angle / 2) by its series near zero, where the quotient loses digits
    k = 2.0 / w * (1.0 - n * n / (3.0 * w * w)) if n < 1e-6 else 2.0 * math.atan2(n, w) / n
    return k * v


@njit(cache=True)
def perturbed(nav: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The navigation state that the error ``e`` says is true when the INS holds ``nav``."""
    out = nav.copy()
    ins.correct(out, e)
    return out


@njit(cache=True)
def error_of(ref: np.ndarray, nav: np.ndarray) -> np.ndarray:
    """The error e (15) of ``ref`` against ``nav``: ``perturbed(ref, e)`` is ``nav``."""
    e = np.empty(N)
    e[0:6] = ref[0:6] - nav[0:6]
    conj = ref[6:10].copy()
    conj[1:4] = -conj[1:4]
    e[6:9] = quat_rotvec(ins.quat_mul(nav[6:10], conj))
    e[9:15] = nav[10:16] - ref[10:16]
    return e


@njit(cache=True)
def propagate(nav: np.ndarray, x: np.ndarray, p: np.ndarray, samples: np.ndarray, prev: np.ndarray,
              mount: np.ndarray, qc: np.ndarray, tau_a: float, tau_g: float) -> tuple[np.ndarray, float]:
    """One epoch: the nominal INS ``nav`` and each sigma point's navigation state through the nonlinear
    mechanization, then mean ``x`` and covariance ``p`` of the sigma points' errors against the new
    nominal state, in place. Bias errors decay as the KF's Gauss-Markov model (exp(-dt / tau)).

    Process noise: the KF's continuous Qc (``ImuNoise.qc``), half of Qc dt added to P before the sigma
    points are drawn (so it goes through the nonlinear propagation: the unscented Phi Qc Phi^T dt / 2) and
    half after: the KF's trapezoid (Phi Qc Phi^T + Qc) dt / 2 without a Phi. Returns (mean f^n, dt)."""
    dt = samples[:, 0].sum()
    half = 0.5 * dt * qc
    pq = p.copy()
    for i in range(N):
        pq[i, i] += half[i]
    pts = sigma_points(x, pq)
    navs = np.empty((M, nav.shape[0]))
    for i in range(M):
        navs[i] = perturbed(nav, pts[i])
        ins.propagate(navs[i], samples, prev, mount)
    f_n, dt = ins.propagate(nav, samples, prev, mount)
    decay_a, decay_g = math.exp(-dt / tau_a), math.exp(-dt / tau_g)
    errs = np.empty((M, N))
    for i in range(M):
        errs[i] = error_of(nav, navs[i])
        errs[i, 9:12] *= decay_a
        errs[i, 12:15] *= decay_g
    mean, cov = moments(errs)
    x[:] = mean
    for i in range(N):
        cov[i, i] += half[i]
    p[:, :] = 0.5 * (cov + cov.T)
    return f_n, dt


@njit(cache=True)
def correct(x: np.ndarray, p: np.ndarray, pts: np.ndarray, zs: np.ndarray, y: np.ndarray, r: np.ndarray,
            gate: float, gated: int) -> float:
    """Unscented measurement update: sigma points ``pts`` and their predicted measurements ``zs`` (rows),
    innovation ``y`` = z - mean prediction. In place unless the chi-square of the first ``gated``
    innovation components exceeds ``gate`` (as ``_kf_kernels.update``). Returns that chi-square."""
    zm, pzz = moments(zs)
    pzz += r
    dx = pts - (W_MEAN0 * pts[0] + W * pts[1:].sum(axis=0))
    dz = zs - zm
    pxz = W_COV0 * np.outer(dx[0], dz[0]) + W * (dx[1:].T @ dz[1:])
    yg = y[:gated]
    # 1-D @ 1-D is a scalar; numpy's stubs type every @ as an array
    chi2: float = yg @ np.linalg.solve(pzz[:gated, :gated], yg)  # type: ignore[assignment]
    if chi2 > gate:
        return chi2
    k = pxz @ np.linalg.inv(pzz)
    x += k @ y
    p[:, :] = p - k @ pzz @ k.T
    p[:, :] = 0.5 * (p + p.T)
    return chi2


@njit(cache=True)
def gps_update(x: np.ndarray, p: np.ndarray, nav: np.ndarray, fix: np.ndarray, sigma: np.ndarray,
               gate: float) -> float:
    """GPS position + velocity (``_kf_kernels.gps_update``'s arguments): each sigma point predicts the fix
    as its navigation state's lat, lon, h, ve, vn, vu; R in the state's units (``_kf_kernels.gps_noise``).
    The gate looks at the position innovation (3 dof), as the KF's."""
    r = kf.gps_noise(nav, sigma)
    pts = sigma_points(x, p)
    zs = np.empty((M, 6))
    for i in range(M):
        zs[i] = perturbed(nav, pts[i])[0:6]
    zm = W_MEAN0 * zs[0] + W * zs[1:].sum(axis=0)
    return correct(x, p, pts, zs, fix - zm, r, gate, 3)


@njit(cache=True)
def heading(q: np.ndarray) -> float:
    """Heading (rad, clockwise from north) of the body x axis of attitude quaternion ``q``."""
    c = ins.quat_dcm(q)
    return math.atan2(c[0, 0], c[1, 0])


@njit(cache=True)
def heading_update(x: np.ndarray, p: np.ndarray, nav: np.ndarray, compass: float, sigma: float,
                   gate: float) -> float:
    """Compass heading (true, rad; ``sigma`` its 1-sigma), nonlinear: each sigma point's heading is that of
    its true attitude exp([psi x]) C_computed, unwrapped about the INS heading so that points either side of
    +-pi average correctly; the innovation compass - mean prediction is wrapped to [-pi, pi)."""
    ref = heading(nav[6:10])
    pts = sigma_points(x, p)
    zs = np.empty((M, 1))
    for i in range(M):
        q = ins.quat_mul(ins.rotvec_quat(pts[i, 6:9]), nav[6:10])
        zs[i, 0] = ref + kf.wrap(heading(q) - ref)
    zm = W_MEAN0 * zs[0, 0] + W * zs[1:, 0].sum()
    y = np.array([kf.wrap(compass - zm)])
    return correct(x, p, pts, zs, y, np.array([[sigma * sigma]]), gate, 1)


@njit(cache=True)
def epoch(nav: np.ndarray, x: np.ndarray, p: np.ndarray, samples: np.ndarray, last: np.ndarray,
          f_n: np.ndarray, mount: np.ndarray, qc: np.ndarray, tau_a: float, tau_g: float) -> float:
    """``_kf_kernels.epoch`` (the filter's step) with this module's ``propagate``."""
    return kf.keep(*propagate(nav, x, p, samples, last, mount, qc, tau_a, tau_g), samples, last, f_n)


refresh(globals(), ins, kf)
