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
from fusion.kf import Kf


class Ukf(Kf):
    """The unscented filter: ``Kf``'s constructor, settings, ``reset`` and ``copy``; its time update and
    measurement updates are ``_ukf_kernels``'."""

    kernels = _k
