"""Land-vehicle constraints as Kalman measurements over the paper's 15-state error order.

State order (``fusion.kf``): dL, dlambda (rad), dh (m), dVe, dVn, dVu (m/s), psi_e, psi_n, psi_u (rad),
accelerometer biases (m/s^2), gyro drifts (rad/s) in body axes; errors = INS - true, C_computed =
(I - [psi x]) C_true, body x forward, y left, z up.

- NHC (non-holonomic constraint): a car on the road does not slide sideways nor lift off, so its body
  velocity has zero lateral (y) and vertical (z) components. With v_b = C_n^b v_n, the computed body
  velocity is C_n^b (I + [psi x]) (v_n + dV) = v_b + C_n^b dV - C_n^b [v_n x] psi to first order, so the
  measurement z = computed v_b[y, z] has H = [0 | C_n^b | -C_n^b [v_n x] | 0 | 0] in those two rows.
- ZUPT (zero-velocity update): at a stop the true velocity is zero, so z = computed v_n, H = [0 | I | 0...].

Each model gives (z, H); the innovation handed to the filter is z - H x, because an open-loop filter (KF2)
carries a non-zero x. ``StopDetector`` says when the vehicle stands still, from the IMU alone (the
spread of short block means of specific force and rate against the sensor's own white-noise level),
interlocked with the filter's speed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from fusion import _kf_kernels
from fusion.ins import dcm
from fusion.kf import ImuNoise, Kf

Array = NDArray[np.float64]
N = 15


@dataclass(frozen=True)
class ConstraintNoise:
    """1-sigma noise of the constraints and how often they are applied.

    ``nhc`` (m/s): what the lateral / vertical velocity of a real car departs from zero by (side slip
    in turns, suspension travel, what is left of the IMU-to-vehicle misalignment) [ASSUMPTION; 0.3 did
    better than 0.1 on both the real rtklibexplorer drive (15 vs 19 m mean outage RMS) and the simulated
    suburban one (11.6 vs 12.4 m)]; ``zupt`` (m/s): residual motion at a stop (engine rock)
    [ASSUMPTION]; ``interval`` (s): at most one update of each kind per interval (their errors are
    correlated over the interval); ``gate``: chi-square probability beyond which an update is rejected
    (a turn with real side slip, a stop detected while creeping).
    """

    nhc: float = 0.3
    zupt: float = 0.02
    interval: float = 0.2
    gate: float = 0.9999


def skew(v: Array) -> Array:
    """[v x] as a matrix."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def nhc_model(nav: Array, body_to_vehicle: Array | None = None) -> tuple[Array, Array]:
    """NHC at navigation state ``nav``: z (2,) = computed vehicle-frame velocity (y, z) in m/s, and H (2, 15).

    ``body_to_vehicle``: the rotation from the INS body axes (the configured IMU mount) to the vehicle's
    own axes, where the constraint holds (``MountEstimator``); None: they coincide.
    """
    c_nb = dcm(nav).T
    if body_to_vehicle is not None:
        c_nb = body_to_vehicle @ c_nb
    v_n = nav[3:6]
    h = np.zeros((2, N))
    h[:, 3:6] = c_nb[1:3]
    h[:, 6:9] = -(c_nb @ skew(v_n))[1:3]
    return (c_nb @ v_n)[1:3], h


def zupt_model(nav: Array) -> tuple[Array, Array]:
    """ZUPT at ``nav``: z (3,) = computed ENU velocity (m/s), and H (3, 15)."""
    h = np.zeros((3, N))
    h[:, 3:6] = np.eye(3)
    return nav[3:6].copy(), h


def innovation(z: Array, h: Array, x: Array) -> Array:
    """z - H x: what the measurement says beyond the filter's current error estimate."""
    return z - h @ x


class Constraints:
    """Applies NHC always and ZUPT at detected stops to one filter, each at most once per interval.

    ``apply(kf, nav, t, still)`` at every INS epoch: ``nav`` is the navigation state the filter's error
    refers to (the INS for KF1, the A-INS for KF2), ``t`` the epoch time (s), ``still`` the detector's
    verdict. Counts of accepted and rejected updates are kept for reports and tests.
    """

    def __init__(self, noise: ConstraintNoise = ConstraintNoise()) -> None:
        self.noise = noise
        self.limits = {2: float(chi2.ppf(noise.gate, 2)), 3: float(chi2.ppf(noise.gate, 3))}
        self._last = -math.inf
        self.accepted = {"nhc": 0, "zupt": 0}
        self.rejected = {"nhc": 0, "zupt": 0}
        # The update kernel is loaded now, as the navigator is made, not at the first update inside a
        # live loop: at rest the first ZUPT waits for the stop detector's window and the NHC for a mount.
        _kf_kernels.update(np.zeros(N), np.eye(N), np.zeros(2), np.zeros((2, N)), np.eye(2), 1.0, 2)

    def apply(self, kf: Kf, nav: Array, t: float, still: bool, body_to_vehicle: Array | None = None,
              nhc: bool = True) -> None:
        """One epoch's constraint updates (none if the last was less than ``interval`` ago);
        ``body_to_vehicle`` as ``nhc_model`` takes it; ``nhc`` False: ZUPT only."""
        if t - self._last < self.noise.interval - 1e-9:
            return
        self._last = t
        if still:
            z, h = zupt_model(nav)
            self._count("zupt", kf.update(z, h, self.noise.zupt, self.limits[3]))
        if nhc:
            z, h = nhc_model(nav, body_to_vehicle)
            self._count("nhc", kf.update(z, h, self.noise.nhc, self.limits[2]))

    def _count(self, kind: str, ok: bool) -> None:
        (self.accepted if ok else self.rejected)[kind] += 1


class MountEstimator:
    """The vehicle's forward axis in INS body axes, from GPS-aided velocity: a real installation is a few
    degrees off the configured mount (rtklibexplorer's drive: about 5 deg yaw, 7 deg pitch), and at
    15 m/s every degree is 0.26 m/s of apparent side or vertical velocity, which the NHC would then
    force the INS to believe.

    ``add(nav)`` with the GPS-corrected INS state (KF1 while fixes come in) sums the direction of the
    body-axis velocity whenever the speed exceeds ``min_speed`` (m/s); ``body_to_vehicle`` is the
    rotation whose first row is that mean direction (roll about it is not observable this way and is
    taken as zero), or None before ``min_samples`` were summed.

    ``prior``: (pitch, yaw) of the forward axis (rad, as ``angles``) known before the drive (given in the
    configuration, or what an earlier run of the same installation estimated): used from the start, so
    the NHC holds from the first minute, until the drive's own ``min_samples`` replace it. Those are
    measured through an INS the NHC has held to the prior, so they refine a prior that is nearly right
    and do not find one that is far off.
    """

    def __init__(self, min_speed: float = 5.0, min_samples: int = 60,
                 prior: tuple[float, float] | None = None) -> None:
        self.min_speed = min_speed
        self.min_samples = min_samples
        self._sum = np.zeros(3)
        self.samples = 0
        self.body_to_vehicle: Array | None = None if prior is None else vehicle_axes(forward(*prior))

    def add(self, nav: Array) -> None:
        v_b = dcm(nav).T @ nav[3:6]
        speed = math.sqrt(v_b @ v_b)
        if speed <= self.min_speed:
            return
        self._sum += v_b / speed
        self.samples += 1
        if self.samples >= self.min_samples:
            self.body_to_vehicle = vehicle_axes(self._sum / math.sqrt(self._sum @ self._sum))

    @property
    def angles(self) -> tuple[float, float] | None:
        """(pitch, yaw) of the vehicle's forward axis in body axes (rad; nose up, to the left positive)."""
        r = self.body_to_vehicle
        if r is None:
            return None
        return math.asin(r[0, 2]), math.atan2(r[0, 1], r[0, 0])


def forward(pitch: float, yaw: float) -> Array:
    """The unit forward axis in body axes at ``pitch`` (nose up) and ``yaw`` (to the left), rad."""
    return np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])


def vehicle_axes(x: Array) -> Array:
    """The body-to-vehicle rotation whose first row is the forward axis ``x`` (unit, body axes), its
    left axis level in the body (roll about the forward axis taken as zero)."""
    y = np.array([-x[1], x[0], 0.0]) / math.hypot(x[0], x[1])  # z_body x forward: level, left
    return np.array([x, y, [-y[1] * x[2], y[0] * x[2], y[1] * x[0] - y[0] * x[1]]])


class StopDetector:
    """Standstill from the IMU: the spread of block means of specific force and of rate is at the
    sensor's own white-noise level.

    Samples are averaged in blocks of ``block`` (default 0.25 s at 100 Hz); over the last ``blocks`` of
    them (3 s) the root of the summed per-axis variances of the block means is compared with what white
    noise alone gives, sqrt(3) * density / sqrt(block time), times ``factor``. At 100 Hz the IMU-440's white
    noise (0.17 m/s^2 per sample) hides a car's vibration, so raw-sample variance does not tell a stop
    from a cruise; block means keep the dynamics (braking, turning, creeping off) and average the noise
    down. A cruise on a smooth straight road looks as still as a stop, hence the speed interlock
    ``max_speed`` (m/s) on the filter's own speed: ZUPT is only for a vehicle that has slowed down.
    """

    def __init__(self, noise: ImuNoise | None = None, rate: float = 100.0, block: int = 25, blocks: int = 12,
                 factor: float = 1.45, max_speed: float = 1.5) -> None:
        noise = noise or ImuNoise()
        block_time = block / rate
        self.accel_limit = factor * math.sqrt(3.0) * noise.accel_vrw / math.sqrt(block_time)
        self.gyro_limit = factor * math.sqrt(3.0) * noise.gyro_arw / math.sqrt(block_time)
        self.block = block
        self.max_speed = max_speed
        self._means: deque[Array] = deque(maxlen=blocks)
        self._sum = np.zeros(6)
        self._count = 0
        self.spread = (math.inf, math.inf)  # accel (m/s^2), gyro (rad/s) of the last full window

    @property
    def quiet(self) -> bool:
        """True when the IMU alone looks still over the last window."""
        return self.spread[0] < self.accel_limit and self.spread[1] < self.gyro_limit

    def add(self, samples: Array) -> None:
        """Feed one epoch of samples (``fusion.ins.EpochBuffer`` layout: dt, accel, gyro; sensor axes)."""
        for row in samples[:, 1:7]:
            self._sum += row
            self._count += 1
            if self._count == self.block:
                self._means.append(self._sum / self.block)
                self._sum = np.zeros(6)
                self._count = 0
                if len(self._means) == self._means.maxlen:
                    m = np.array(self._means)
                    v = m.var(axis=0)
                    self.spread = (math.sqrt(v[:3].sum()), math.sqrt(v[3:].sum()))

    def still(self, nav: Array) -> bool:
        """Standstill: the IMU is quiet and the filter's horizontal speed is under ``max_speed``."""
        return self.quiet and math.hypot(nav[3], nav[4]) < self.max_speed
