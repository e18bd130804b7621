"""Numba kernels of the strapdown INS (private; ``fusion.ins`` is the API); numpy twin: ``_twin_kernels``.

Navigation state ``nav`` (float64[16]): lat, lon (rad), h (m), ve, vn, vu (m/s), attitude quaternion
body -> ENU (w, x, y, z), accelerometer bias (m/s^2) and gyro drift (rad/s) estimates in body axes that
are subtracted from every sample. Body x forward, y left, z up.

Samples (float64[n, 7]): dt (s, since the previous sample), accel (m/s^2) and gyro (rad/s) in sensor axes.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir  # type: ignore[import-untyped]
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic, overload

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


def fma(a: float, b: float, c: float) -> float:
    """a * b + c. Compiled, rounded once (the processor's fused multiply-add, as BLAS's kernels sum);
    interpreted (the numpy twin), twice."""
    return a * b + c


@intrinsic
def _fused(typingctx, a, b, c):
    """llvm.fma.f64: a * b + c rounded once."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(d, [d, d, d]), "llvm.fma.f64")
        return builder.call(fn, args)

    return sig, codegen


@overload(fma)
def _fma_compiled(a, b, c):
    def impl(a, b, c):
        return _fused(float(a), float(b), float(c))  # type: ignore[call-arg]  # typingctx is numba's

    return impl


@njit(cache=True)
def mat_vec3(m: np.ndarray, v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    """m @ (v0, v1, v2) for a 3 x 3 ``m`` without a BLAS call: each row summed as the BLAS's dgemv sums
    it on this machine's kernels (m1 v1, then + m0 v0, then + m2 v2, fused), which gives its numbers to
    the bit (a call cost about as much as the rest of a sample's arithmetic)."""
    return (fma(m[0, 2], v2, fma(m[0, 0], v0, m[0, 1] * v1)),
            fma(m[1, 2], v2, fma(m[1, 0], v0, m[1, 1] * v1)),
            fma(m[2, 2], v2, fma(m[2, 0], v0, m[2, 1] * v1)))


@njit(cache=True)
def radii(lat: float) -> tuple[float, float]:
    """Meridian and prime-vertical radii (m)."""
    s2 = math.sin(lat) ** 2
    w = math.sqrt(1.0 - E2 * s2)
    return A * (1.0 - E2) / w**3, A / w


@njit(cache=True)
def earth_radii(lat: float) -> tuple[float, float]:
    """``fusion.earth.radii`` of one latitude to the bit: its cube is pow()'s, as numpy's is, where
    ``radii`` (the INS's, kept as it is) multiplies, which differs in the last bit now and then."""
    s2 = math.sin(lat) ** 2
    w = math.sqrt(1.0 - E2 * s2)
    return A * (1.0 - E2) / w**3.0, A / w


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

    Written out in scalars (the vector form allocated some thirty small arrays per sample); every sum and
    product is the vector form's, in its order, so the numbers are the same to the bit; the mount's
    products are ``mat_vec3``, BLAS's sums without its calls.
    """
    ab0, ab1, ab2 = nav[10], nav[11], nav[12]
    gb0, gb1, gb2 = nav[13], nav[14], nav[15]
    f0, f1, f2 = mat_vec3(mount, prev[0], prev[1], prev[2])
    g0, g1, g2 = mat_vec3(mount, prev[3], prev[4], prev[5])
    f00, f01, f02 = f0 - ab0, f1 - ab1, f2 - ab2
    w00, w01, w02 = g0 - gb0, g1 - gb1, g2 - gb2
    a0 = a1 = a2 = 0.0  # alpha: the angle increment so far
    v0 = v1 = v2 = 0.0  # vel: the velocity increment so far
    c0 = c1 = c2 = 0.0  # coning
    s0 = s1 = s2 = 0.0  # sculling
    total = 0.0
    for k in range(samples.shape[0]):
        dt = samples[k, 0]
        f0, f1, f2 = mat_vec3(mount, samples[k, 1], samples[k, 2], samples[k, 3])
        g0, g1, g2 = mat_vec3(mount, samples[k, 4], samples[k, 5], samples[k, 6])
        f10, f11, f12 = f0 - ab0, f1 - ab1, f2 - ab2
        w10, w11, w12 = g0 - gb0, g1 - gb1, g2 - gb2
        dv0, dv1, dv2 = 0.5 * (f00 + f10) * dt, 0.5 * (f01 + f11) * dt, 0.5 * (f02 + f12) * dt
        dh0, dh1, dh2 = 0.5 * (w00 + w10) * dt, 0.5 * (w01 + w11) * dt, 0.5 * (w02 + w12) * dt
        h12 = dt * dt / 12.0
        # coning += 0.5 * cross(alpha, dth) + h12 * cross(w0, w1)
        c0 += 0.5 * (a1 * dh2 - a2 * dh1) + h12 * (w01 * w12 - w02 * w11)
        c1 += 0.5 * (a2 * dh0 - a0 * dh2) + h12 * (w02 * w10 - w00 * w12)
        c2 += 0.5 * (a0 * dh1 - a1 * dh0) + h12 * (w00 * w11 - w01 * w10)
        # sculling += 0.5 * (cross(alpha, dv) + cross(vel, dth)) + h12 * (cross(w0, f1) + cross(f0, w1))
        s0 += (0.5 * ((a1 * dv2 - a2 * dv1) + (v1 * dh2 - v2 * dh1))
               + h12 * ((w01 * f12 - w02 * f11) + (f01 * w12 - f02 * w11)))
        s1 += (0.5 * ((a2 * dv0 - a0 * dv2) + (v2 * dh0 - v0 * dh2))
               + h12 * ((w02 * f10 - w00 * f12) + (f02 * w10 - f00 * w12)))
        s2 += (0.5 * ((a0 * dv1 - a1 * dv0) + (v0 * dh1 - v1 * dh0))
               + h12 * ((w00 * f11 - w01 * f10) + (f00 * w11 - f01 * w10)))
        a0 += dh0
        a1 += dh1
        a2 += dh2
        v0 += dv0
        v1 += dv1
        v2 += dv2
        total += dt
        f00, f01, f02 = f10, f11, f12
        w00, w01, w02 = w10, w11, w12
    dv_b = np.empty(3)  # vel + 0.5 * cross(alpha, vel) + sculling
    dv_b[0] = v0 + 0.5 * (a1 * v2 - a2 * v1) + s0
    dv_b[1] = v1 + 0.5 * (a2 * v0 - a0 * v2) + s1
    dv_b[2] = v2 + 0.5 * (a0 * v1 - a1 * v0) + s2
    dth_b = np.empty(3)  # alpha + coning
    dth_b[0] = a0 + c0
    dth_b[1] = a1 + c1
    dth_b[2] = a2 + c2
    return dv_b, dth_b, total


@njit(cache=True)
def mechanize(nav: np.ndarray, dv_b: np.ndarray, dth_b: np.ndarray, dt: float) -> np.ndarray:
    """Advance ``nav`` in place by one epoch of increments; returns the mean specific force in ENU (m/s^2).

    Attitude: body rotation by the increment's rotation vector, navigation frame rotation by
    (omega_ie + omega_en) dt. Velocity: the specific-force increment (in the epoch's starting body axes,
    the body's turning within the epoch being in its rotation and sculling terms) rotated to ENU, less half
    the navigation frame's rotation, plus gravity and Coriolis at the middle velocity (predictor-corrector).
    Position: trapezoid.

    The velocity is written out in scalars (``nav_rate``'s rates, ``cross`` and gravity's vector as
    numbers), each sum in the vector form's order, so the numbers are the same to the bit.
    """
    lat, h = nav[0], nav[2]
    v00, v01, v02 = nav[3], nav[4], nav[5]
    ie1, ie2, en0, en1, en2 = _rates(lat, h, v00, v01)
    z0, z1, z2 = (0.0 + en0) * dt, (ie1 + en1) * dt, (ie2 + en2) * dt  # zeta = (w_ie + w_en) dt
    c_bn = quat_dcm(nav[6:10])
    d0, d1, d2 = mat_vec3(c_bn, dv_b[0], dv_b[1], dv_b[2])
    dv_n = np.empty(3)
    dv_n[0] = d0 - 0.5 * (z1 * d2 - z2 * d1)  # dv_n -= 0.5 * cross(zeta, dv_n)
    dv_n[1] = d1 - 0.5 * (z2 * d0 - z0 * d2)
    dv_n[2] = d2 - 0.5 * (z0 * d1 - z1 * d0)
    g2 = -gravity(lat, h)
    v1 = _velocity(v00, v01, v02, dv_n, g2, ie1, ie2, en0, en1, en2, v00, v01, v02, dt)
    lat_m = h_m = 0.0
    for _ in range(2):
        vm0, vm1, vm2 = 0.5 * (v00 + v1[0]), 0.5 * (v01 + v1[1]), 0.5 * (v02 + v1[2])
        rm, rn = radii(lat)
        lat_m = lat + 0.5 * dt * vm1 / (rm + h)
        h_m = h + 0.5 * dt * vm2
        ie1, ie2, en0, en1, en2 = _rates(lat_m, h_m, vm0, vm1)
        g2 = -gravity(lat_m, h_m)
        v1 = _velocity(v00, v01, v02, dv_n, g2, ie1, ie2, en0, en1, en2, vm0, vm1, vm2, dt)
    vm0, vm1, vm2 = 0.5 * (v00 + v1[0]), 0.5 * (v01 + v1[1]), 0.5 * (v02 + v1[2])
    rm, rn = radii(lat_m)
    nav[0] = lat + dt * vm1 / (rm + h_m)
    nav[1] += dt * vm0 / ((rn + h_m) * math.cos(lat_m))
    nav[2] = h + dt * vm2
    nav[3:6] = v1
    turn = np.empty(3)  # -(w_ie + w_en) dt
    turn[0] = -(0.0 + en0) * dt
    turn[1] = -(ie1 + en1) * dt
    turn[2] = -(ie2 + en2) * dt
    q = quat_mul(rotvec_quat(turn), quat_mul(nav[6:10], rotvec_quat(dth_b)))
    nav[6:10] = q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return dv_n / dt


@njit(cache=True)
def _rates(lat: float, h: float, ve: float, vn: float) -> tuple[float, float, float, float, float]:
    """``nav_rate`` as numbers: omega_ie^n north and up (its east is 0), omega_en^n east, north, up."""
    rm, rn = radii(lat)
    return (OMEGA_E * math.cos(lat), OMEGA_E * math.sin(lat), -vn / (rm + h), ve / (rn + h),
            ve * math.tan(lat) / (rn + h))


@njit(cache=True)
def _velocity(v00: float, v01: float, v02: float, dv_n: np.ndarray, g2: float, ie1: float, ie2: float,
              en0: float, en1: float, en2: float, u0: float, u1: float, u2: float, dt: float) -> np.ndarray:
    """v0 + dv_n + (g - cross(2 w_ie + w_en, u)) dt, g = (0, 0, ``g2``), element by element."""
    a0, a1, a2 = 2.0 * 0.0 + en0, 2.0 * ie1 + en1, 2.0 * ie2 + en2
    v1 = np.empty(3)
    v1[0] = v00 + dv_n[0] + (0.0 - (a1 * u2 - a2 * u1)) * dt
    v1[1] = v01 + dv_n[1] + (0.0 - (a2 * u0 - a0 * u2)) * dt
    v1[2] = v02 + dv_n[2] + (g2 - (a0 * u1 - a1 * u0)) * dt
    return v1


@njit(cache=True)
def propagate(nav: np.ndarray, samples: np.ndarray, prev: np.ndarray, mount: np.ndarray
              ) -> tuple[np.ndarray, float]:
    """One epoch: increments of the samples, then mechanization. Returns (mean f^n, epoch length)."""
    dv, dth, dt = increments(nav, samples, prev, mount)
    return mechanize(nav, dv, dth, dt), dt


@njit(cache=True)
def group(block: np.ndarray, work: np.ndarray, out: np.ndarray, marks: np.ndarray) -> int:
    """IMU samples into epochs (``fusion.ins.EpochBuffer`` says the rule). ``block`` (n, 7): rows t (s),
    accel, gyro. ``work`` carries everything between calls: [rate (Hz), periods an epoch, newest time
    (NaN before the first sample), periods of the epoch in progress, its rows, missing periods, gaps],
    then the very first sample's accel and gyro (6), then the rows of the epoch in progress (periods an
    epoch x 7). The rows (dt, accel, gyro) of the epochs completed here go into ``out`` (the pending ones
    first) and per epoch [start, end, time of its newest sample] into ``marks`` (n, 3). Returns how many
    epochs were completed. (One array of state, not seven: a kernel call costs per argument.)"""
    rate, per_epoch, t_last = work[0], int(work[1]), work[2]
    periods_so_far, w, missing, gaps = int(work[3]), int(work[4]), int(work[5]), int(work[6])
    first = work[7:13]
    pending = work[13:].reshape((per_epoch, 7))
    out[:w] = pending[:w]
    start = 0
    done = 0
    for i in range(block.shape[0]):
        t = block[i, 0]
        if math.isnan(t_last):
            first[:] = block[i, 1:7]
            t_last = t
            continue
        periods = int(np.rint((t - t_last) * rate))  # round half to even, as Python's round
        t_last = t
        if periods > 1:
            missing += periods - 1
            gaps += 1
        elif periods < 1:
            periods = 1
        out[w, 0] = periods / rate
        out[w, 1:7] = block[i, 1:7]
        w += 1
        periods_so_far += periods
        if periods_so_far >= per_epoch:
            marks[done, 0] = start
            marks[done, 1] = w
            marks[done, 2] = t
            done += 1
            start = w
            periods_so_far = 0
    pending[: w - start] = out[start:w]
    work[2], work[3], work[4], work[5], work[6] = t_last, periods_so_far, w - start, missing, gaps
    return done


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
