"""Strapdown INS in ENU at 20 Hz, fed 100 Hz IMU samples (the paper, section 6.1; docs/method.md#ins).

The IMU reports specific force and angular rate in its own axes; ``mount`` (sensor -> body, default the
IMU-440's x forward, y right, z down to the body's x forward, y left, z up) turns them into body axes.
``EpochBuffer`` groups the samples into epochs of ``per_epoch`` sample periods, timing every sample by its
timestamp in whole periods, so a lost sample stretches the epoch instead of being counted as one period;
``Strapdown`` integrates an epoch into velocity and angle increments (trapezoid per sample, coning and
sculling) and advances position, velocity and attitude with earth rate, transport rate and normal gravity
(``_ins_kernels``).

The navigation state is a float64[16] array (``_ins_kernels`` says the layout); ``nav_state`` builds
one, ``attitude`` / ``dcm`` read it. Attitude: roll (right side down positive), pitch (nose up) and
heading (clockwise from true north) of the body, as ``drivers.attitude`` defines them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers import attitude as attitude_
from fusion import _ins_kernels as _k

Array = NDArray[np.float64]
NAV_SIZE = _k.NAV_SIZE
# C_s^b of the IMU-440 (x forward, y right, z down) in a body x forward, y left, z up.
IMU440_TO_BODY = np.diag([1.0, -1.0, -1.0])


def dcm_quat(c: Array) -> Array:
    """Quaternion (w, x, y, z) of a rotation matrix (Shepperd's method: always the largest pivot)."""
    tr = np.trace(c)
    k = int(np.argmax([tr, c[0, 0], c[1, 1], c[2, 2]]))
    if k == 0:
        w = 0.5 * math.sqrt(1.0 + tr)
        q = [w, (c[2, 1] - c[1, 2]) / (4 * w), (c[0, 2] - c[2, 0]) / (4 * w), (c[1, 0] - c[0, 1]) / (4 * w)]
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        s = 0.5 * math.sqrt(1.0 + c[i, i] - c[j, j] - c[m, m])
        q = [0.0] * 4
        q[0] = (c[m, j] - c[j, m]) / (4 * s)
        q[1 + i] = s
        q[1 + j] = (c[j, i] + c[i, j]) / (4 * s)
        q[1 + m] = (c[m, i] + c[i, m]) / (4 * s)
    quat = np.array(q)
    return quat / np.linalg.norm(quat) * (1.0 if quat[0] >= 0 else -1.0)


def nav_state(lat: float, lon: float, height: float, vel_enu: ArrayLike, roll: float, pitch: float,
              heading: float, accel_bias: ArrayLike = (0.0, 0.0, 0.0),
              gyro_bias: ArrayLike = (0.0, 0.0, 0.0)) -> Array:
    """A navigation state: position (rad, rad, m), ENU velocity (m/s), attitude (rad), bias estimates
    (body axes, m/s^2 and rad/s)."""
    nav = np.empty(NAV_SIZE)
    nav[0:3] = lat, lon, height
    nav[3:6] = vel_enu
    nav[6:10] = dcm_quat(attitude_.dcm(roll, pitch, attitude_.yaw(heading)))
    nav[10:13] = accel_bias
    nav[13:16] = gyro_bias
    return nav


def dcm(nav: Array) -> Array:
    """C_b^n of a navigation state."""
    return _k.quat_dcm(nav[6:10])


def attitude(nav: Array) -> tuple[float, float, float]:
    """Roll, pitch, heading (rad; heading in [0, 2 pi)) of a navigation state."""
    return attitude_.euler(dcm(nav))


@dataclass
class EpochBuffer:
    """Groups IMU samples into epochs of ``per_epoch`` periods of ``rate`` Hz.

    ``add_rows`` takes samples as rows (t, accel, gyro in sensor axes) and returns the epochs they
    completed, each as (the time of its newest sample, its samples: float64[n, 7] dt, accel, gyro); ``add``
    takes one sample. A sample's dt is the time since the previous sample in whole periods (at least
    one): timestamp jitter (under a quarter period either way) does not enter the integration, a lost
    sample does. The very first sample only starts the clock (``first``: its accel and gyro, the left end
    of the first trapezoid). ``missing`` counts the periods that had no sample, ``gaps`` the places where
    samples were lost. The arithmetic is one kernel (``_ins_kernels.group``) for a block of any length:
    the live path hands it one sample, the batch path the samples between two aiding frames.
    """

    rate: float = 100.0
    per_epoch: int = 5

    def __post_init__(self) -> None:
        # the grouping kernel's state (``_ins_kernels.group``): rate, periods an epoch, newest time,
        # periods and rows of the epoch in progress, missing, gaps; the first sample; the pending rows
        self._work = np.zeros(13 + 7 * self.per_epoch)
        self._work[0:3] = self.rate, self.per_epoch, math.nan
        self.first = self._work[7:13]
        self._marks = np.empty((16, 3))  # per epoch completed in a call: start, end, newest time

    @property
    def t_last(self) -> float | None:
        """Time of the newest sample (s)."""
        t = float(self._work[2])
        return None if math.isnan(t) else t

    @property
    def missing(self) -> int:
        return int(self._work[5])

    @property
    def gaps(self) -> int:
        return int(self._work[6])

    def add_rows(self, block: Array) -> list[tuple[float, Array]]:
        """Add samples, rows (t s, accel, gyro; float64[n, 7]) in time order; returns the epochs completed:
        (t of its newest sample, its samples), oldest first. Each call's epochs are views of one new
        array, never written again."""
        n = block.shape[0]
        if n > len(self._marks):
            self._marks = np.empty((n, 3))
        out = np.empty((int(self._work[4]) + n, 7))
        done = _k.group(block, self._work, out, self._marks)
        if not done:
            return []
        return [(t, out[int(a):int(b)]) for a, b, t in self._marks[:done].tolist()]

    def add(self, t: float, accel: ArrayLike, gyro: ArrayLike) -> Array | None:
        """Add one sample at ``t`` (s); returns the completed epoch's samples or None."""
        # accel and gyro are 3-sequences (tuples or arrays); ArrayLike's stubs do not say it is iterable
        done = self.add_rows(np.array([(t, *accel, *gyro)], dtype=np.float64))  # type: ignore[misc]
        return done[0][1] if done else None


class Strapdown:
    """The INS: a navigation state advanced epoch by epoch.

    ``nav``: the state (``nav_state``) at the time of ``last_sample``: accel and gyro (sensor axes, 6 values)
    of the sample before the first epoch, the left end of its first trapezoid; ``mount``: C_s^b.
    """

    def __init__(self, nav: Array, last_sample: ArrayLike, mount: ArrayLike = IMU440_TO_BODY) -> None:
        self.nav = np.array(nav, dtype=np.float64)
        self.mount = np.ascontiguousarray(mount, dtype=np.float64)
        self.last = np.array(last_sample, dtype=np.float64)
        self.f_n = np.zeros(3)

    def epoch(self, samples: Array) -> float:
        """Advance by one epoch of samples (``EpochBuffer`` layout); returns its length (s). The mean
        specific force in ENU over it is left in ``f_n`` (for the filter's error model)."""
        self.f_n, dt = _k.propagate(self.nav, samples, self.last, self.mount)
        self.last[:] = samples[-1, 1:7]
        return dt

    def copy(self) -> Strapdown:
        """An independent INS in the same state (the auxiliary INS starts so)."""
        other = Strapdown(self.nav, self.last, self.mount)
        other.f_n = self.f_n.copy()
        return other

    def correct(self, x: Array) -> None:
        """Feed back an error state estimate (``fusion.kf`` order; errors = INS - true)."""
        _k.correct(self.nav, np.ascontiguousarray(x, dtype=np.float64))
