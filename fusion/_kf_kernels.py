"""Numba kernels of the 15-state error-state Kalman filter (private; ``fusion.kf`` is the API).

State order (the paper's eq. 4): dL, dlambda (rad), dh (m), dVe, dVn, dVu (m/s), psi_e, psi_n, psi_u (rad),
accelerometer biases (m/s^2) and gyro drifts (rad/s) in body axes. Errors are INS minus true;
C_computed = (I - [psi x]) C_true. Plain numpy twin: ``_twin_kernels``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drivers import attitude
from drivers.numba_cache import refresh
from fusion import _ins_kernels as ins

N = 15


@njit(cache=True)
def skew(v: np.ndarray) -> np.ndarray:
    s = np.zeros((3, 3))
    s[0, 1] = -v[2]
    s[0, 2] = v[1]
    s[1, 0] = v[2]
    s[1, 2] = -v[0]
    s[2, 0] = -v[1]
    s[2, 1] = v[0]
    return s


@njit(cache=True)
def error_dynamics(nav: np.ndarray, f_n: np.ndarray, tau_a: float, tau_g: float) -> np.ndarray:
    """F of eqs. (1)-(3) with the Gauss-Markov biases of eq. (5): d(error)/dt = F error.

    Eq. (1) psi' = d(w_ie) + d(w_en) - (w_ie + w_en) x psi - C_b^n drift; eq. (2) dV' = f x psi
    - (2 d(w_ie) + d(w_en)) x V - (2 w_ie + w_en) x dV + C_b^n bias, plus the vertical gravity gradient
    2 g / R dh; eq. (3) position (with the height terms and the sec-tan term written out).

    The blocks are written into F entry by entry (each the value the matrix form gives, to the bit: a
    skew matrix's zeros and their signs included); the two products with [V x] stay matrix products.
    """
    lat, h, ve, vn = nav[0], nav[2], nav[3], nav[4]
    rm, rn = ins.radii(lat)
    rmh, rnh = rm + h, rn + h
    sl, cl = math.sin(lat), math.cos(lat)
    tl = sl / cl
    w_ie, w_en = ins.nav_rate(lat, h, ve, vn)
    c_bn = ins.quat_dcm(nav[6:10])
    # d(w_ie) and d(w_en) as matrices on (dL, dlambda, dh) and on dV.
    m_ie = np.zeros((3, 3))
    m_ie[1, 0] = -ins.OMEGA_E * sl
    m_ie[2, 0] = ins.OMEGA_E * cl
    m_en_p = np.zeros((3, 3))
    m_en_p[0, 2] = vn / rmh**2
    m_en_p[1, 2] = -ve / rnh**2
    m_en_p[2, 0] = ve / (cl * cl * rnh)
    m_en_p[2, 2] = -ve * tl / rnh**2
    m_en_v = np.zeros((3, 3))
    m_en_v[0, 1] = -1.0 / rmh
    m_en_v[1, 0] = 1.0 / rnh
    m_en_v[2, 0] = tl / rnh
    f = np.zeros((N, N))
    # position
    f[0, 4] = 1.0 / rmh
    f[0, 2] = -vn / rmh**2
    f[1, 3] = 1.0 / (rnh * cl)
    f[1, 0] = ve * tl / (rnh * cl)
    f[1, 2] = -ve / (rnh**2 * cl)
    f[2, 5] = 1.0
    # velocity
    v_x = skew(nav[3:6])
    m_p = np.empty((3, 3))  # 2 m_ie + m_en_p
    for i in range(3):
        for j in range(3):
            m_p[i, j] = 2.0 * m_ie[i, j] + m_en_p[i, j]
    vp = v_x @ m_p
    vv = v_x @ m_en_v
    rot = _skew_entries(2.0 * w_ie[0] + w_en[0], 2.0 * w_ie[1] + w_en[1], 2.0 * w_ie[2] + w_en[2])
    fs = _skew_entries(f_n[0], f_n[1], f_n[2])
    turn = _skew_entries(w_ie[0] + w_en[0], w_ie[1] + w_en[1], w_ie[2] + w_en[2])
    for i in range(3):
        for j in range(3):
            f[3 + i, j] = vp[i, j]
            f[3 + i, 3 + j] = vv[i, j] - rot[3 * i + j]
            f[3 + i, 6 + j] = fs[3 * i + j]
            f[3 + i, 9 + j] = c_bn[i, j]
            f[6 + i, j] = m_ie[i, j] + m_en_p[i, j]
            f[6 + i, 3 + j] = m_en_v[i, j]
            f[6 + i, 6 + j] = -turn[3 * i + j]
            f[6 + i, 12 + j] = -c_bn[i, j]
    f[5, 2] += 2.0 * ins.gravity(lat, h) / math.sqrt(rm * rn)
    # biases
    for i in range(9, 12):
        f[i, i] = -1.0 / tau_a
    for i in range(12, 15):
        f[i, i] = -1.0 / tau_g
    return f


@njit(cache=True)
def _skew_entries(v0: float, v1: float, v2: float) -> tuple[float, float, float, float, float, float, float,
                                                           float, float]:
    """``skew((v0, v1, v2))`` row by row, as nine numbers (its zeros are +0.0, as np.zeros leaves them)."""
    return 0.0, -v2, v1, v2, 0.0, -v0, -v1, v0, 0.0


@njit(cache=True)
def predict(x: np.ndarray, p: np.ndarray, f: np.ndarray, dt: float, qc: np.ndarray) -> None:
    """Time update over dt (s), in place: Phi = I + F dt + (F dt)^2 / 2 (second order), Q_k by the
    trapezoid (Phi Qc Phi^T + Qc) dt / 2 with Qc = G Q G^T diagonal (``qc``), P symmetrised.

    The matrix products are BLAS's; the sums and scalings around them run in place, each entry the
    value the array expressions gave, in their order."""
    fdt = f * dt
    phi = fdt @ fdt
    for i in range(N):
        for j in range(N):
            phi[i, j] = ((1.0 if i == j else 0.0) + fdt[i, j]) + 0.5 * phi[i, j]
    x[:] = phi @ x
    pq = np.empty((N, N))  # Phi diag(qc)
    for i in range(N):
        for j in range(N):
            pq[i, j] = phi[i, j] * qc[j]
    half = 0.5 * dt
    q = pq @ phi.T
    pp = phi @ p @ phi.T
    for i in range(N):  # + Q_k
        for j in range(N):
            if i == j:
                pp[i, j] += half * q[i, j] + half * qc[i]
            else:
                pp[i, j] += half * q[i, j]
    for i in range(N):
        for j in range(i, N):
            v = 0.5 * (pp[i, j] + pp[j, i])
            p[i, j] = v
            p[j, i] = v


@njit(cache=True)
def propagate(nav: np.ndarray, x: np.ndarray, p: np.ndarray, samples: np.ndarray, prev: np.ndarray,
              mount: np.ndarray, qc: np.ndarray, tau_a: float, tau_g: float) -> tuple[np.ndarray, float]:
    """One epoch of INS and filter: mechanize the samples, then the time update at the epoch's start
    state (the error model's coefficients vary slowly against 50 ms). Returns (mean f^n, dt)."""
    f_lin = nav.copy()
    f_n, dt = ins.propagate(nav, samples, prev, mount)
    predict(x, p, error_dynamics(f_lin, f_n, tau_a, tau_g), dt, qc)
    return f_n, dt


@njit(cache=True)
def update(x: np.ndarray, p: np.ndarray, y: np.ndarray, h: np.ndarray, r: np.ndarray, gate: float,
           gated: int) -> float:
    """Measurement update with innovation ``y`` = z - H x, in place unless the chi-square of the first
    ``gated`` components of the innovation (y^T S^-1 y over them) exceeds ``gate``. Joseph form keeps P
    symmetric positive definite. Returns that chi-square."""
    s = h @ p @ h.T + r
    s_inv = np.linalg.inv(s)
    yg = y[:gated]
    # 1-D @ 1-D is a scalar; numpy's stubs type every @ as an array
    chi2: float = yg @ np.linalg.solve(s[:gated, :gated], yg)  # type: ignore[assignment]
    if chi2 > gate:
        return chi2
    k = p @ h.T @ s_inv
    x += k @ y
    a = np.eye(N) - k @ h
    p[:, :] = a @ p @ a.T + k @ r @ k.T
    p[:, :] = 0.5 * (p + p.T)
    return chi2


@njit(cache=True)
def heading_row(nav: np.ndarray) -> tuple[float, np.ndarray]:
    """INS heading (rad, clockwise from north) and d(heading)/d(error state) (15)."""
    c = ins.quat_dcm(nav[6:10])
    xe, xn, xu = c[0, 0], c[1, 0], c[2, 0]
    hh = xe * xe + xn * xn
    row = np.zeros(N)
    row[6] = -xu * xe / hh
    row[7] = -xu * xn / hh
    row[8] = 1.0
    return math.atan2(xe, xn), row


@njit(cache=True)
def wrap(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def gps_noise(nav: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """R (6 x 6) of a GPS fix whose 1-sigma noise is ``sigma`` (m, m, m, m/s, m/s, m/s; east, north, up),
    in the state's units (rad for latitude and longitude)."""
    rm, rn = ins.radii(nav[0])
    r = np.zeros((6, 6))
    r[0, 0] = (sigma[1] / (rm + nav[2])) ** 2
    r[1, 1] = (sigma[0] / ((rn + nav[2]) * math.cos(nav[0]))) ** 2
    r[2, 2] = sigma[2] ** 2
    for i in range(3, 6):
        r[i, i] = sigma[i] ** 2
    return r


@njit(cache=True)
def gps_update(x: np.ndarray, p: np.ndarray, nav: np.ndarray, fix: np.ndarray, sigma: np.ndarray,
               gate: float) -> float:
    """GPS position + velocity (eq. 7): ``fix`` = lat, lon (rad), h (m), ve, vn, vu (m/s); ``sigma`` their
    1-sigma noise in metres and m/s (east, north, up; positions turned into radians here). The gate looks
    at the position innovation (3 dof): jumps are a position fault (multipath), while the velocity
    innovation mostly measures the INS's own drift."""
    r = gps_noise(nav, sigma)
    h = np.zeros((6, N))
    for i in range(6):
        h[i, i] = 1.0
    y = nav[0:6] - fix - h @ x
    return update(x, p, y, h, r, gate, 3)


@njit(cache=True)
def heading_update(x: np.ndarray, p: np.ndarray, nav: np.ndarray, heading: float, sigma: float,
                   gate: float) -> float:
    """Compass heading (true, rad): innovation INS - compass wrapped to [-pi, pi), then H x."""
    hdg, row = heading_row(nav)
    h = row.reshape(1, N)
    y = np.array([wrap(hdg - heading) - row @ x])
    r = np.array([[sigma * sigma]])
    return update(x, p, y, h, r, gate, 1)


@njit(cache=True)
def epoch(nav: np.ndarray, x: np.ndarray, p: np.ndarray, samples: np.ndarray, last: np.ndarray,
          f_n: np.ndarray, mount: np.ndarray, qc: np.ndarray, tau_a: float, tau_g: float) -> float:
    """``propagate``, and the INS's bookkeeping in place: ``f_n`` (3) the epoch's mean f^n, ``last`` (6)
    its newest sample (accel, gyro), the left end of the next epoch's first trapezoid. Returns dt (s).
    One call per filter and epoch instead of a kernel call, a tuple and a slice write."""
    mean, dt = propagate(nav, x, p, samples, last, mount, qc, tau_a, tau_g)
    return keep(mean, dt, samples, last, f_n)


@njit(cache=True)
def epoch_pair(nav: np.ndarray, x: np.ndarray, p: np.ndarray, last: np.ndarray, f_n: np.ndarray,
               mount: np.ndarray, qc: np.ndarray, tau_a: float, tau_g: float, nav2: np.ndarray,
               x2: np.ndarray, p2: np.ndarray, last2: np.ndarray, f_n2: np.ndarray, mount2: np.ndarray,
               qc2: np.ndarray, tau_a2: float, tau_g2: float, samples: np.ndarray) -> float:
    """``epoch`` of two filters over the same samples (KF1 with the INS, KF2 with the A-INS), the first's
    arguments and then the second's; returns dt (s). One kernel call an epoch where there were two."""
    dt = epoch(nav, x, p, samples, last, f_n, mount, qc, tau_a, tau_g)
    epoch(nav2, x2, p2, samples, last2, f_n2, mount2, qc2, tau_a2, tau_g2)
    return dt


@njit(cache=True)
def keep(mean: np.ndarray, dt: float, samples: np.ndarray, last: np.ndarray, f_n: np.ndarray) -> float:
    """``mean`` into ``f_n`` and the newest of ``samples`` into ``last``; returns ``dt``."""
    f_n[:] = mean
    last[:] = samples[-1, 1:7]
    return dt


@njit(cache=True)
def solution(nav: np.ndarray, p: np.ndarray, lat: float, h: float) -> tuple[float, float, float, float, float,
                                                                               float, float, float, float]:
    """What a solution reports beside its position (``lat`` rad, ``h`` m: the INS's, or a corrector's):
    the INS's ENU velocity, roll, pitch and heading (``drivers.attitude.euler``), and the 1-sigma
    position east, north, up (m) of the filter's covariance ``p`` at that position. One kernel call an
    epoch where the interpreter made six."""
    roll, pitch, heading = attitude.euler(ins.quat_dcm(nav[6:10]))
    rm, rn = ins.earth_radii(lat)
    return (nav[3], nav[4], nav[5], roll, pitch, heading, math.sqrt(p[1, 1]) * (rn + h) * math.cos(lat),
            math.sqrt(p[0, 0]) * (rm + h), math.sqrt(p[2, 2]))


refresh(globals(), ins, attitude)
