"""Numba kernels of the strapdown INS (private; ``fusion.ins`` is the API); numpy twin: ``_twin_kernels``.

Navigation state ``nav`` (float64[16]): lat, lon (rad), h (m), ve, vn, vu (m/s), attitude quaternion
body -> ENU (w, x, y, z), accelerometer bias (m/s^2) and gyro drift (rad/s) estimates in body axes that
are subtracted from every sample. Body x forward, y left, z up.

Samples (float64[n, 7]): dt (s, since the previous sample), accel (m/s^2) and gyro (rad/s) in sensor axes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# WGS-84 (the figures of fusion.earth; numba needs them as module constants).
A = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)
B = A * (1.0 - F)
OMEGA_E = 7.292115e-5
GM = 3.986004418e14
GAMMA_E = 9.7803253359
GAMMA_P = 9.8321849378
K_SOMIGLIANA = B * GAMMA_P / (A * GAMMA_E) - 1.0
M_GRAV = OMEGA_E**2 * A**2 * B / GM
NAV_SIZE = 16


@njit(cache=True)
def radii(lat: float) -> tuple[float, float]:
    """Meridian and prime-vertical radii (m)."""
    s2 = math.sin(lat) ** 2
    w = math.sqrt(1.0 - E2 * s2)
    return A * (1.0 - E2) / w**3, A / w


@njit(cache=True)
def gravity(lat: float, h: float) -> float:
    """Normal gravity (m/s^2), as fusion.earth.gravity."""
    s2 = math.sin(lat) ** 2
    g0 = GAMMA_E * (1.0 + K_SOMIGLIANA * s2) / math.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - 2.0 / A * (1.0 + F + M_GRAV - 2.0 * F * s2) * h + 3.0 / A**2 * h * h)


@njit(cache=True)
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=True)
def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    out[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    out[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    out[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    out[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]
    return out


@njit(cache=True)
def rotvec_quat(v: np.ndarray) -> np.ndarray:
    """Quaternion of the rotation vector ``v`` (rad)."""
    a = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    out = np.empty(4)
    out[0] = math.cos(0.5 * a)
    # sin(a/2)/a by its series near zero, where the quotient loses digits
    k = 0.5 - a * a / 48.0 if a < 1e-4 else math.sin(0.5 * a) / a
    out[1] = k * v[0]
    out[2] = k * v[1]
    out[3] = k * v[2]
    return out


@njit(cache=True)
def quat_dcm(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[0], q[1], q[2], q[3]
    c = np.empty((3, 3))
    c[0, 0] = w * w + x * x - y * y - z * z
    c[0, 1] = 2.0 * (x * y - w * z)
    c[0, 2] = 2.0 * (x * z + w * y)
    c[1, 0] = 2.0 * (x * y + w * z)
    c[1, 1] = w * w - x * x + y * y - z * z
    c[1, 2] = 2.0 * (y * z - w * x)
    c[2, 0] = 2.0 * (x * z - w * y)
    c[2, 1] = 2.0 * (y * z + w * x)
    c[2, 2] = w * w - x * x - y * y + z * z
    return c


@njit(cache=True)
def nav_rate(lat: float, h: float, ve: float, vn: float) -> tuple[np.ndarray, np.ndarray]:
    """Earth rate omega_ie^n and transport rate omega_en^n in ENU (rad/s)."""
    rm, rn = radii(lat)
    w_ie = np.array([0.0, OMEGA_E * math.cos(lat), OMEGA_E * math.sin(lat)])
    w_en = np.array([-vn / (rm + h), ve / (rn + h), ve * math.tan(lat) / (rn + h)])
    return w_ie, w_en


@njit(cache=True)
def increments(nav: np.ndarray, samples: np.ndarray, prev: np.ndarray, mount: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, float]:
    """Velocity and angle increments (body axes) over the samples, with coning and sculling.

    Each sample is trapezoid-integrated with the one before it (``prev``: the last sample of the previous
    epoch, sensor axes): the rates are taken as linear between samples, so a gap is bridged by linear
    interpolation over its real length. Biases are removed first. The coning and sculling sums (the
    recursive sums over the samples plus each sample's own h^2 / 12 terms) are exact for such rates.
    """
    alpha = np.zeros(3)
    vel = np.zeros(3)
    coning = np.zeros(3)
    sculling = np.zeros(3)
    f0 = mount @ prev[0:3] - nav[10:13]
    w0 = mount @ prev[3:6] - nav[13:16]
    total = 0.0
    for k in range(samples.shape[0]):
        dt = samples[k, 0]
        f1 = mount @ samples[k, 1:4] - nav[10:13]
        w1 = mount @ samples[k, 4:7] - nav[13:16]
        dv = 0.5 * (f0 + f1) * dt
        dth = 0.5 * (w0 + w1) * dt
        h12 = dt * dt / 12.0
        coning += 0.5 * cross(alpha, dth) + h12 * cross(w0, w1)
        sculling += 0.5 * (cross(alpha, dv) + cross(vel, dth)) + h12 * (cross(w0, f1) + cross(f0, w1))
        alpha += dth
        vel += dv
        total += dt
        f0 = f1
        w0 = w1
    return vel + 0.5 * cross(alpha, vel) + sculling, alpha + coning, total


@njit(cache=True)
def mechanize(nav: np.ndarray, dv_b: np.ndarray, dth_b: np.ndarray, dt: float) -> np.ndarray:
    """Advance ``nav`` in place by one epoch of increments; returns the mean specific force in ENU (m/s^2).

    Attitude: body rotation by the increment's rotation vector, navigation frame rotation by
    (omega_ie + omega_en) dt. Velocity: the specific-force increment (in the epoch's starting body axes,
    the body's turning within the epoch being in its rotation and sculling terms) rotated to ENU, less half
    the navigation frame's rotation, plus gravity and Coriolis at the middle velocity (predictor-corrector).
    Position: trapezoid.
    """
    lat, h = nav[0], nav[2]
    v0 = nav[3:6].copy()
    w_ie, w_en = nav_rate(lat, h, v0[0], v0[1])
    zeta = (w_ie + w_en) * dt
    c_bn = quat_dcm(nav[6:10])
    dv_n = c_bn @ dv_b
    dv_n -= 0.5 * cross(zeta, dv_n)
    g = np.array([0.0, 0.0, -gravity(lat, h)])
    v1 = v0 + dv_n + (g - cross(2.0 * w_ie + w_en, v0)) * dt
    for _ in range(2):
        vm = 0.5 * (v0 + v1)
        rm, rn = radii(lat)
        lat_m = lat + 0.5 * dt * vm[1] / (rm + h)
        h_m = h + 0.5 * dt * vm[2]
        w_ie, w_en = nav_rate(lat_m, h_m, vm[0], vm[1])
        g[2] = -gravity(lat_m, h_m)
        v1 = v0 + dv_n + (g - cross(2.0 * w_ie + w_en, vm)) * dt
    vm = 0.5 * (v0 + v1)
    rm, rn = radii(lat_m)
    nav[0] = lat + dt * vm[1] / (rm + h_m)
    nav[1] += dt * vm[0] / ((rn + h_m) * math.cos(lat_m))
    nav[2] = h + dt * vm[2]
    nav[3:6] = v1
    q = quat_mul(rotvec_quat(-(w_ie + w_en) * dt), quat_mul(nav[6:10], rotvec_quat(dth_b)))
    nav[6:10] = q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return dv_n / dt


@njit(cache=True)
def propagate(nav: np.ndarray, samples: np.ndarray, prev: np.ndarray, mount: np.ndarray
              ) -> tuple[np.ndarray, float]:
    """One epoch: increments of the samples, then mechanization. Returns (mean f^n, epoch length)."""
    dv, dth, dt = increments(nav, samples, prev, mount)
    return mechanize(nav, dv, dth, dt), dt


@njit(cache=True)
def correct(nav: np.ndarray, x: np.ndarray) -> None:
    """Closed-loop feedback of an error state (the KF's order, errors = INS - true): position, velocity,
    attitude (psi: C_computed = (I - [psi x]) C_true) and the residual biases, in place."""
    nav[0] -= x[0]
    nav[1] -= x[1]
    nav[2] -= x[2]
    nav[3] -= x[3]
    nav[4] -= x[4]
    nav[5] -= x[5]
    q = quat_mul(rotvec_quat(x[6:9]), nav[6:10])
    nav[6:10] = q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    nav[10:16] += x[9:15]
