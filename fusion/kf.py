"""The 15-state error-state Kalman filter of the paper (section 3.2, eqs. 1-7) and the KF2 window.

``Kf``: state x and covariance P in the paper's order (dL, dlambda, dh, dVe, dVn, dVu, psi_e, psi_n,
psi_u, accelerometer biases, gyro drifts; body axes; errors = INS - true). ``propagate`` runs one INS
epoch and the time update (F from the error equations, second-order Phi, Q from ``ImuNoise``);
``update_gps`` / ``update_heading`` are the measurement updates of eq. (7), each gated by the chi-square
of its innovation (``Gate``). KF1 is closed loop: after an update the Navigator feeds x back into the INS
(``Strapdown.correct``) and calls ``reset``.

``CompassWindow`` is KF2 with its auxiliary INS: restarted from KF1/INS, then open loop, compass only; its
``delta_p_c`` is the paper's PUPE delta P_C.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from fusion import _kf_kernels as _k
from fusion import earth
from fusion.ins import Strapdown

Array = NDArray[np.float64]
N = _k.N
DEG = math.pi / 180.0
HOUR = 3600.0
G = 9.80665
# solution(nav, p, lat, h): an epoch's reported velocity, attitude and 1-sigma position (the kernel itself:
# called every epoch, a wrapper would cost as much as the arithmetic)
solution = _k.solution


@dataclass(frozen=True)
class ImuNoise:
    """Stochastic model of the IMU for Q and the initial bias uncertainty; IMU-440 defaults.

    Figures as ``firmware_sim.errors.IMU440`` takes them: ``accel_vrw`` 1 m/s/sqrt(h) and ``gyro_arw``
    4.5 deg/sqrt(h) [DATASHEET]; in-run bias ``*_bias_sigma``: the root-sum-square of the bias
    instability and the Gauss-Markov drift (accel 1 mg and 0.5 mg, gyro 10 deg/h and 0.003 deg/s
    [ASSUMPTION of that model]); correlation times ``*_bias_tau`` 600 s / 800 s (GAVLab's IMU440 model);
    turn-on bias ``*_turn_on`` (P0) 5 mg and 0.25 deg/s (datasheet limits 15 mg and 0.75 deg/s as
    3 sigma). ``vibration_vrw`` [TUNED]: extra velocity noise density for the vehicle's vibration, which is
    long-memory (fGn, H about 0.9) and so integrates into velocity like a wandering bias: about 0.2 m/s
    in 10 s for the simulator's car, where the datasheet VRW alone gives 0.05 m/s.
    Units: m/s/sqrt(s), rad/sqrt(s), m/s^2, rad/s, s.
    """

    accel_vrw: float = 1.0 / math.sqrt(HOUR)
    vibration_vrw: float = 0.05
    gyro_arw: float = 4.5 * DEG / math.sqrt(HOUR)
    accel_bias_sigma: float = math.hypot(1e-3, 0.5e-3) * G
    accel_bias_tau: float = 600.0
    gyro_bias_sigma: float = math.hypot(10.0 * DEG / HOUR, 0.003 * DEG)
    gyro_bias_tau: float = 800.0
    accel_turn_on: float = 5e-3 * G
    gyro_turn_on: float = 0.25 * DEG

    def qc(self) -> Array:
        """Diagonal of G Q G^T (15): white noise into velocity and attitude (C_b^n keeps it isotropic),
        the Gauss-Markov driving noise 2 sigma^2 / tau (eq. 5) into the biases."""
        q = np.zeros(N)
        q[3:6] = self.accel_vrw**2 + self.vibration_vrw**2
        q[6:9] = self.gyro_arw**2
        q[9:12] = 2.0 * self.accel_bias_sigma**2 / self.accel_bias_tau
        q[12:15] = 2.0 * self.gyro_bias_sigma**2 / self.gyro_bias_tau
        return q


@dataclass(frozen=True)
class AidingNoise:
    """Measurement noise (1 sigma) and gating. GPS: ``gps_position`` 3 m and ``gps_velocity`` 0.05 m/s
    (the paper, section 6.1), positions replaced by the fix's HFOM / VFOM when it has them and
    ``use_fom``; ``gps_velocity_up`` 0.1 m/s [ASSUMPTION: twice the horizontal, as receivers' vertical is];
    compass: ``compass`` (rad; [ASSUMPTION] 1 deg: the C100's 0.5 deg rms plus residual deviation),
    applied at most every ``compass_interval`` s (its errors are correlated over seconds). An update
    whose innovation chi-square exceeds the ``gate`` quantile is rejected, unless ``max_rejections``
    in a row were (then the filter, not the sensor, is the likelier fault)."""

    gps_position: float = 3.0
    gps_velocity: float = 0.05
    gps_velocity_up: float = 0.1
    use_fom: bool = True
    compass: float = 1.0 * DEG
    compass_interval: float = 1.0
    gate: float = 0.9999
    max_rejections: int = 5


class Gate:
    """Chi-square innovation gate for measurements of ``dof`` dimensions."""

    def __init__(self, dof: int, probability: float, max_rejections: int) -> None:
        self.limit = float(chi2.ppf(probability, dof)) if probability < 1.0 else math.inf
        self.max_rejections = max_rejections
        self.rejected = 0  # in a row
        self.total_rejected = 0

    @property
    def threshold(self) -> float:
        """The chi-square to test the next innovation against."""
        return math.inf if self.rejected >= self.max_rejections else self.limit

    def record(self, chi_square: float, threshold: float) -> bool:
        """Note the outcome of one update; True when it was accepted."""
        ok = chi_square <= threshold
        self.rejected = 0 if ok else self.rejected + 1
        self.total_rejected += not ok
        return ok


def initial_covariance(lat: float, height: float, pos_std: ArrayLike, vel_std: ArrayLike, att_std: ArrayLike,
                       noise: ImuNoise) -> Array:
    """P0 (diagonal) from 1-sigma position (m; east, north, up, at ``lat`` rad, ``height`` m), velocity
    (m/s; ENU) and attitude (rad; psi_e, psi_n, psi_u) uncertainties and the turn-on bias spreads."""
    p = np.zeros((N, N))
    d = np.zeros(N)
    d[0:3] = (np.asarray(pos_std, dtype=float)[[1, 0, 2]] * metres_to_state(lat, height)) ** 2
    d[3:6] = np.square(vel_std)
    d[6:9] = np.square(att_std)
    d[9:12] = noise.accel_turn_on**2
    d[12:15] = noise.gyro_turn_on**2
    p[np.diag_indices(N)] = d
    return p


def metres_to_state(lat: float, height: float) -> Array:
    """Scale from (east, north, up) metres to the state's (dL, dlambda, dh): diag entries (3,)."""
    return np.array(state_per_metre(lat, height))


def state_per_metre(lat: float, height: float) -> tuple[float, float, float]:
    """``metres_to_state``'s entries as numbers: dL per north metre, dlambda per east metre, dh per up
    metre (a caller working in floats, each epoch)."""
    rm, rn = earth.radii(lat)
    return float(1.0 / (rm + height)), float(1.0 / ((rn + height) * math.cos(lat))), 1.0


def position_enu(x: Array, lat: float, height: float) -> Array:
    """(dL, dlambda, dh) of an error state as east, north, up metres."""
    rm, rn = earth.radii(lat)
    return np.array([x[1] * (rn + height) * math.cos(lat), x[0] * (rm + height), x[2]])


class Kf:
    """The 15-state error-state KF. ``p0``: initial covariance (position block in rad^2, rad^2, m^2).
    ``kernels``: the module whose numba kernels do the filter's arithmetic (``fusion.ukf`` swaps it)."""

    kernels = _k

    def __init__(self, p0: Array, noise: ImuNoise = ImuNoise(), aiding: AidingNoise = AidingNoise()) -> None:
        self.x = np.zeros(N)
        self.p = np.array(p0, dtype=np.float64)
        self.noise = noise
        self.aiding = aiding
        self.qc = noise.qc()
        self.gps_gate = Gate(3, aiding.gate, aiding.max_rejections)
        self.heading_gate = Gate(1, aiding.gate, aiding.max_rejections)

    def propagate(self, ins: Strapdown, samples: Array) -> float:
        """One INS epoch of ``samples`` and the filter's time update over it; returns dt (s)."""
        noise = self.noise
        return self.kernels.epoch(ins.nav, self.x, self.p, samples, ins.last, ins.f_n, ins.mount, self.qc,
                                  noise.accel_bias_tau, noise.gyro_bias_tau)

    def propagate_beside(self, ins: Strapdown, samples: Array, other: Kf, other_ins: Strapdown) -> float:
        """``propagate`` of this filter on ``ins`` and of ``other`` on ``other_ins`` (KF2 beside KF1) over
        the same samples, in one kernel call when both run this filter's kernels and they have one
        (``epoch_pair``); returns dt (s)."""
        pair = getattr(self.kernels, "epoch_pair", None)
        if pair is None or other.kernels is not self.kernels:
            dt = self.propagate(ins, samples)
            other.propagate(other_ins, samples)
            return dt
        a, b = self.noise, other.noise
        return pair(ins.nav, self.x, self.p, ins.last, ins.f_n, ins.mount, self.qc, a.accel_bias_tau,
                    a.gyro_bias_tau, other_ins.nav, other.x, other.p, other_ins.last, other_ins.f_n,
                    other_ins.mount, other.qc, b.accel_bias_tau, b.gyro_bias_tau, samples)

    def update_gps(self, nav: Array, fix: Array, sigma: Array) -> bool:
        """GPS position (lat, lon rad, h m) and ENU velocity update; ``sigma`` (6): their 1-sigma in m
        and m/s (east, north, up). False when gated out."""
        limit = self.gps_gate.threshold
        return self.gps_gate.record(self.kernels.gps_update(self.x, self.p, nav, fix, sigma, limit), limit)

    def update_heading(self, nav: Array, heading: float) -> bool:
        """Compass update with the true heading (rad, clockwise from north). False when gated out."""
        limit = self.heading_gate.threshold
        chi = self.kernels.heading_update(self.x, self.p, nav, heading, self.aiding.compass, limit)
        return self.heading_gate.record(chi, limit)

    def update(self, z: Array, h: Array, sigma: float, gate: float) -> bool:
        """A linear measurement z = H x + v (v white, 1-sigma ``sigma`` per component), in Joseph form;
        rejected (False, the filter untouched) when the innovation's chi-square exceeds ``gate``. For the
        aids the filter does not know itself (vehicle constraints)."""
        r = np.eye(len(z)) * sigma * sigma
        h = np.ascontiguousarray(h, dtype=np.float64)
        chi = _k.update(self.x, self.p, z - h @ self.x, h, r, gate, len(z))
        return bool(chi <= gate)

    def reset(self) -> None:
        """Zero the error state (after it was fed back into the INS)."""
        self.x[:] = 0.0

    def copy(self) -> Kf:
        """An independent filter with the same state, covariance and settings (gate counters fresh)."""
        other = type(self)(self.p, self.noise, self.aiding)
        other.x[:] = self.x
        return other


class CompassWindow:
    """KF2 and the auxiliary INS (A-INS) over one window (the paper's Fig. 1a).

    ``restart`` copies the INS and KF1 (its error state already fed back, so KF2 starts from zero with
    KF1's covariance); afterwards both run open loop, KF2 aided by the compass alone, never fed back.
    ``delta_p_c``: KF2's estimate of the A-INS position error (dL, dlambda, dh; ``delta_p_c_enu`` in
    metres); ``start``: when the window began (s). Works with any filter that has the ``Kf`` interface.
    """

    def __init__(self) -> None:
        self.ains: Strapdown | None = None
        self.kf: Kf | None = None
        self.start: float | None = None

    @property
    def active(self) -> bool:
        return self.kf is not None

    def restart(self, ins: Strapdown, kf1: Kf, t: float) -> None:
        """Begin a window at time ``t`` (s) from the INS and KF1 as they are now."""
        self.ains = ins.copy()
        self.kf = kf1.copy()
        self.kf.reset()
        self.start = t

    def _running(self) -> tuple[Strapdown, Kf]:
        """The A-INS and KF2 of the window ``restart`` began."""
        assert self.ains is not None and self.kf is not None, "no window before the first restart"
        return self.ains, self.kf

    def propagate_beside(self, kf1: Kf, ins: Strapdown, samples: Array) -> None:
        """One epoch of KF1's time update on the INS and, beside it, of the A-INS and KF2's (one kernel call
        where the filters have one: ``Kf.propagate_beside``)."""
        ains, kf = self._running()
        kf1.propagate_beside(ins, samples, kf, ains)

    def update_heading(self, heading: float) -> bool:
        """KF2's compass update (true heading, rad)."""
        ains, kf = self._running()
        return kf.update_heading(ains.nav, heading)

    @property
    def delta_p_c(self) -> Array:
        return self._running()[1].x[0:3].copy()

    @property
    def delta_p_c_enu(self) -> Array:
        ains, kf = self._running()
        return position_enu(kf.x, ains.nav[0], ains.nav[2])
