"""Unscented Kalman filter over the same 15-state error model (the paper's UKF baseline, table 3).

The interface is ``fusion.kf.Kf``'s (propagate, update_gps, update_heading, reset, copy), so the
Navigator, the closed loop and the KF2 window use either. Differences from the KF: the time update passes
sigma points through the discretised error dynamics, and the compass update uses the exact (nonlinear)
heading of each sigma point's attitude instead of the linearised row; the GPS update is linear in the
error state, where the unscented update equals the KF's.
"""

from __future__ import annotations

from fusion import _ukf_kernels as _k
from fusion.ins import Strapdown
from fusion.kf import Array, Kf


class Ukf(Kf):
    """The unscented filter; ``Kf``'s constructor and settings."""

    def propagate(self, ins: Strapdown, samples: Array) -> float:
        ins.f_n, dt = _k.propagate(ins.nav, self.x, self.p, samples, ins.last, ins.mount, self.qc,
                                   self.noise.accel_bias_tau, self.noise.gyro_bias_tau)
        ins.last[:] = samples[-1, 1:7]
        return dt

    def update_gps(self, nav: Array, fix: Array, sigma: Array) -> bool:
        limit = self.gps_gate.threshold
        return self.gps_gate.record(_k.gps_update(self.x, self.p, nav, fix, sigma, limit), limit)

    def update_heading(self, nav: Array, heading: float) -> bool:
        limit = self.heading_gate.threshold
        chi = _k.heading_update(self.x, self.p, nav, heading, self.aiding.compass, limit)
        return self.heading_gate.record(chi, limit)

