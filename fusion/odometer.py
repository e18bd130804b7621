"""The vehicle's wheel speed as a Kalman measurement: the ``-odo`` aid.

The wheel-based speed (J1939 CCVS1, SPN 84, as ``drivers.j1939`` decodes it) is the vehicle's speed along
its own forward axis, times an unknown scale factor (the tyre's true rolling radius against the one the
controller was set up with), some tens of milliseconds late, and wrong while a wheel slips.

- Measurement: z = v_f(INS at t - latency) - wheel / (1 + k), with v_f = r C_n^b v_n the INS velocity
  along the vehicle's forward axis ``r`` (the first row of ``MountEstimator.body_to_vehicle``, body x
  until the mount is known) and, to first order in the error state, H = [0 | r C_n^b | -r C_n^b [v_n x]
  | 0 | 0], the forward row of the NHC's model (``fusion.constraints.nhc_model``). With the NHC's two
  rows it is the whole vehicle-frame velocity, so in a GPS outage the INS keeps its speed and its tilt.
- Scale factor and latency (``ScaleEstimator``): estimated while GPS is up, from the wheel speed against
  the GPS-aided INS speed, by least squares per candidate latency (0 to 150 ms); the latency with the
  smallest residual wins. A separate small estimator rather than two more filter states: the 15-state
  filter, its kernels and the results of every method without the odometer stay exactly as they are;
  both figures are observable only with GPS, and in an outage a filter state would be frozen at its last
  value just as the estimate is. What the separate estimate costs is the correlation between scale and
  velocity error, which the measurement's noise covers (``OdometerNoise.scale``).
- Latency: the INS's forward speed is kept for the last half second (``SpeedHistory``), and the wheel
  speed is compared with it at the time the wheel speed holds.
- Slip and faults: the noise grows with the forward acceleration (a tyre slips in proportion to the
  force it carries), and each update is gated by the chi-square of its innovation, as the constraints
  are; a rejected update is counted and the filter goes on. Samples at hard acceleration or braking, or
  that disagree with the estimate by far, do not train the scale factor. Below ``min_speed`` the signal
  reads zero or too few wheel teeth to trust; stops are the ZUPT's.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from fusion import _kf_kernels
from fusion.constraints import skew
from fusion.ins import dcm
from fusion.kf import Kf

Array = NDArray[np.float64]
N = 15
LATENCIES = tuple(round(0.01 * k, 2) for k in range(16))  # s: the candidate latencies, 0 to 150 ms


@dataclass(frozen=True)
class OdometerNoise:
    """The wheel-speed measurement's settings.

    ``sigma`` (m/s): its white noise (tooth spacing, quantisation, what the latency estimate leaves)
    [ASSUMPTION]; ``scale``: the scale factor's uncertainty once estimated, as a share of the speed;
    ``slip``: the slip a tyre may have per m/s^2 of forward acceleration, as a share of the speed
    [ASSUMPTION: twice a typical tyre's]; ``gate``: chi-square probability beyond which an update is
    rejected (a spinning or locked wheel, a CAN fault); ``min_speed`` (m/s): slower wheel speeds are not
    used; ``latencies`` (s): the candidates the estimator chooses from; ``min_samples``: GPS fixes
    matched with the wheel speed before the scale factor is trusted (1 Hz: a minute of driving);
    ``max_accel`` (m/s^2): harder
    acceleration or braking does not train the scale factor, nor speeds under ``train_speed`` (m/s);
    ``history`` (s): how much of the INS's past speed is kept."""

    sigma: float = 0.05
    scale: float = 0.001
    slip: float = 0.01
    gate: float = 0.9999
    min_speed: float = 1.0
    latencies: tuple[float, ...] = LATENCIES
    min_samples: int = 60
    max_accel: float = 1.0
    train_speed: float = 3.0
    history: float = 0.5


class SpeedHistory:
    """A speed (m/s) per epoch over the last ``span`` s, read at any time in between by linear
    interpolation (clamped to the oldest and newest); ``shift`` adds a correction to every value, so that
    the history stays the filter's best estimate of the past speeds."""

    def __init__(self, span: float = 0.5) -> None:
        self.span = span
        self._t: deque[float] = deque()
        self._v: deque[float] = deque()

    def add(self, t: float, v: float) -> None:
        self._t.append(t)
        self._v.append(v)
        while self._t and self._t[0] < t - self.span:
            self._t.popleft()
            self._v.popleft()

    def clear(self) -> None:
        self._t.clear()
        self._v.clear()

    def shift(self, dv: float) -> None:
        for i in range(len(self._v)):
            self._v[i] += dv

    def __len__(self) -> int:
        return len(self._t)

    def at(self, t: float | Array) -> float | Array:
        n = len(self._t)
        return np.interp(t, np.fromiter(self._t, float, n), np.fromiter(self._v, float, n))

    def slope(self, over: float = 0.2) -> float:
        """The mean rate of change (per s) over the last ``over`` s (0 with fewer than two epochs)."""
        if len(self._t) < 2:
            return 0.0
        t1 = self._t[-1]
        t0 = max(self._t[0], t1 - over)
        if t1 - t0 <= 0.0:
            return 0.0
        return float((self._v[-1] - float(self.at(t0))) / (t1 - t0))


class ScaleEstimator:
    """The wheel speed's scale factor k (wheel = (1 + k) true speed) and latency, from the GPS fixes'
    speed: for each candidate latency the least-squares k of the wheel speed that long after each fix
    against the fix's speed, and its residual; the latency with the smallest residual is the estimate.

    The fixes, not the INS, are the reference: once the wheel speed aids the INS, the INS's speed is
    partly the wheel speed itself, and an estimate against it would only confirm whatever it began with.
    A fix is used once the wheel speeds after it cover the longest candidate latency.
    """

    def __init__(self, noise: OdometerNoise = OdometerNoise()) -> None:
        self.noise = noise
        self.latencies = np.array(noise.latencies, dtype=np.float64)
        m = len(self.latencies)
        self._sxx, self._sxy, self._syy = np.zeros(m), np.zeros(m), np.zeros(m)
        self._wheel = SpeedHistory(2.0 + float(self.latencies.max()))
        self._fixes: deque[tuple[float, float, float]] = deque()  # (t, GPS speed, forward acceleration)
        self.samples = 0
        self.skipped = 0

    @property
    def ready(self) -> bool:
        return self.samples >= self.noise.min_samples

    def _best(self) -> int:
        residual = self._syy - self._sxy**2 / self._sxx
        return int(np.argmin(residual))

    @property
    def scale_factor(self) -> float:
        """k (0 before any sample)."""
        if self.samples == 0:
            return 0.0
        j = self._best()
        return float(self._sxy[j] / self._sxx[j] - 1.0)

    @property
    def latency(self) -> float:
        """s (0 before any sample)."""
        return float(self.latencies[self._best()]) if self.samples else 0.0

    def add_fix(self, t: float, speed: float, accel: float) -> None:
        """A GPS fix's speed (m/s) at ``t`` (s), the vehicle's forward acceleration then (m/s^2)."""
        if speed >= self.noise.train_speed and abs(accel) <= self.noise.max_accel:
            self._fixes.append((t, speed, accel))

    def add_wheel(self, t: float, wheel: float) -> None:
        """A wheel speed (m/s) that arrived at ``t`` (s)."""
        self._wheel.add(t, wheel)
        horizon = t - float(self.latencies.max()) - 0.05
        while self._fixes and self._fixes[0][0] <= horizon:
            tf, speed, _ = self._fixes.popleft()
            if len(self._wheel) >= 2:
                self._train(tf, speed)

    def _train(self, t: float, speed: float) -> None:
        y = np.asarray(self._wheel.at(t + self.latencies))  # the wheel speed each candidate later
        if np.any(y < self.noise.min_speed):
            return
        if self.ready:
            j = self._best()
            expected = (1.0 + self.scale_factor) * speed
            if abs(y[j] - expected) > 5.0 * self.noise.sigma + 0.02 * expected:
                self.skipped += 1  # a slipping wheel or a fault: not what the tyre's radius is
                return
        self._sxx += speed * speed
        self._sxy += speed * y
        self._syy += y * y
        self.samples += 1


def forward_axis(body_to_vehicle: Array | None) -> Array:
    """The vehicle's forward axis in INS body axes (body x while the mount is not known)."""
    return np.array([1.0, 0.0, 0.0]) if body_to_vehicle is None else np.asarray(body_to_vehicle[0])


def forward_model(nav: Array, axis: Array) -> tuple[float, Array]:
    """The INS velocity along the vehicle's forward ``axis`` (m/s) and its H row (1, 15)."""
    row = axis @ dcm(nav).T  # r C_n^b
    v_n = nav[3:6]
    h = np.zeros((1, N))
    h[0, 3:6] = row
    h[0, 6:9] = -(row @ skew(v_n))
    return float(row @ v_n), h


class WheelSpeedAid:
    """The ``-odo`` aid of one method: the scale-factor estimator and the updates of KF1 (fed back into
    the INS) and KF2 (open loop). ``epoch`` at every INS epoch with the wheel speeds that became due;
    counts of accepted and rejected updates per filter are kept for reports and tests."""

    def __init__(self, noise: OdometerNoise = OdometerNoise()) -> None:
        self.noise = noise
        self.limit = float(chi2.ppf(noise.gate, 1))
        self.estimator = ScaleEstimator(noise)
        self._forward = (SpeedHistory(noise.history), SpeedHistory(noise.history))  # KF1's INS, KF2's A-INS
        self._window_start: float | None = None
        self.accepted = {"kf1": 0, "kf2": 0}
        self.rejected = {"kf1": 0, "kf2": 0}
        self.zero_while_moving = 0  # readings under min_speed while the INS drives: a stuck or dead sender
        self.last: tuple[float, float] | None = None  # (t, m/s) of the latest wheel speed
        # The update kernel is loaded as the navigator is made, not at the first wheel speed inside a live
        # loop (``fusion.navigator.warm`` runs three seconds at rest, with no wheel speed).
        _kf_kernels.update(np.zeros(N), np.eye(N), np.zeros(1), np.zeros((1, N)), np.eye(1), 1.0, 1)

    def epoch(self, t: float, ins_nav: Array, kf1: Kf, ains_nav: Array | None, kf2: Kf | None,
              window_start: float | None, speeds: tuple[tuple[float, float], ...],
              fix: tuple[float, Array] | None, body_to_vehicle: Array | None,
              correct: Callable[[], None]) -> None:
        """One epoch at ``t`` (s): the histories grow, the GPS ``fix`` KF1 took ((t, [lat, lon, h, ve, vn,
        vu]) or None) and the wheel ``speeds`` ((t, m/s) each) train the estimator and, once it is ready,
        the wheel speeds update KF1 (then ``correct()`` feeds KF1 back into the INS) and KF2 over the
        A-INS ``ains_nav``."""
        axis = forward_axis(body_to_vehicle)
        v1, _ = forward_model(ins_nav, axis)
        self._forward[0].add(t, v1)
        if ains_nav is not None:
            if window_start != self._window_start:  # a new A-INS: its past is the INS's, not the old one's
                self._window_start = window_start
                self._forward[1].clear()
            self._forward[1].add(t, forward_model(ains_nav, axis)[0])
        accel = self._forward[0].slope()
        if fix is not None:
            self.estimator.add_fix(fix[0], float(math.sqrt(fix[1][3:6] @ fix[1][3:6])), accel)
        for ts, wheel in speeds:
            self.last = (ts, wheel)
            self.estimator.add_wheel(ts, wheel)
            if not self.estimator.ready:
                continue
            if wheel < self.noise.min_speed:
                if v1 > self.noise.train_speed:  # not a stop (the ZUPT's): a fault, not measured
                    self.zero_while_moving += 1
                continue
            k, latency = self.estimator.scale_factor, self.estimator.latency
            measured = wheel / (1.0 + k)
            sigma = math.sqrt(self.noise.sigma**2 + (self.noise.scale * measured) ** 2
                              + (self.noise.slip * accel * measured) ** 2)
            before = forward_model(ins_nav, axis)[0]
            if self._update(kf1, ins_nav, axis, self._forward[0], ts - latency, measured, sigma, "kf1"):
                correct()
                self._forward[0].shift(forward_model(ins_nav, axis)[0] - before)
            if kf2 is not None and ains_nav is not None:
                self._update(kf2, ains_nav, axis, self._forward[1], ts - latency, measured, sigma, "kf2")

    def _update(self, kf: Kf, nav: Array, axis: Array, history: SpeedHistory, t_ref: float, measured: float,
                sigma: float, which: str) -> bool:
        _, h = forward_model(nav, axis)
        z = np.array([float(history.at(t_ref)) - measured])
        ok = kf.update(z, h, sigma, self.limit)
        (self.accepted if ok else self.rejected)[which] += 1
        return ok
