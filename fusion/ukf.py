"""The unscented INS/GPS filter (the paper's UKF baseline, table 3), nonlinear where the KF linearises.

``Ukf`` has ``fusion.kf.Kf``'s interface and meaning (x: the 15-state error of the navigation state it is
given, errors = INS - true, psi a rotation vector; P its covariance), so the Navigator's closed loop (KF1:
x fed back into the INS by ``Strapdown.correct`` after each accepted update, then ``reset``) and the KF2 /
A-INS ``CompassWindow`` (a ``copy``, open loop, compass only) run it unchanged: KF2 of the ``ukf`` method is
a UKF too.

What differs from the KF (``_ukf_kernels`` has the details): the time update draws 31 sigma points of the
error, applies each to the navigation state and runs it through the full nonlinear strapdown mechanization
(the KF's own INS kernel, per sigma point and epoch), then takes the mean and covariance of their errors
against the propagated INS; no F, no Phi. Process noise: the KF's ``ImuNoise`` Qc, half of Qc dt before the
sigma points are drawn (it is propagated with them) and half after, the unscented form of the KF's
trapezoid. GPS and compass updates evaluate each sigma point's predicted fix and heading (unwrapped about
the INS heading, innovation wrapped), gated by the innovation's chi-square like the KF. Between updates
the mean error is generally not zero (the nonlinear propagation shifts it); KF1 feeds it back with the
next accepted update.
"""

from __future__ import annotations

from fusion import _ukf_kernels as _k
from fusion.ins import Strapdown
from fusion.kf import Array, Kf


class Ukf(Kf):
    """The unscented filter; ``Kf``'s constructor, settings, ``reset`` and ``copy``."""

    def propagate(self, ins: Strapdown, samples: Array) -> float:
        """One epoch of the INS and of its sigma points, and the unscented time update; returns dt (s)."""
        ins.f_n, dt = _k.propagate(ins.nav, self.x, self.p, samples, ins.last, ins.mount, self.qc,
                                   self.noise.accel_bias_tau, self.noise.gyro_bias_tau)
        ins.last[:] = samples[-1, 1:7]
        return dt

    def update_gps(self, nav: Array, fix: Array, sigma: Array) -> bool:
        """GPS position (lat, lon rad, h m) and ENU velocity; ``sigma`` (6) their 1-sigma in m and m/s
        (east, north, up). False when gated out."""
        limit = self.gps_gate.threshold
        return self.gps_gate.record(_k.gps_update(self.x, self.p, nav, fix, sigma, limit), limit)

    def update_heading(self, nav: Array, heading: float) -> bool:
        """Compass update with the true heading (rad, clockwise from north). False when gated out."""
        limit = self.heading_gate.threshold
        chi = _k.heading_update(self.x, self.p, nav, heading, self.aiding.compass, limit)
        return self.heading_gate.record(chi, limit)
