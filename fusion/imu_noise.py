"""The IMU's noise identified from its own samples at a standstill, instead of assumed from a datasheet.

At rest the samples are the sensor's noise about a constant (gravity, earth rate, the biases), and the
vibration of an idling engine. Their overlapping Allan deviation (IEEE Std 952; the simulator's
``firmware_sim.allan`` fits the whole curve, this needs only its white-noise part) gives per axis
the white-noise density: the velocity random walk of the accelerometers and the angle random walk of
the gyros, with whatever vibration the unit sees at rest counted in. A stop of tens of seconds reaches
cluster times of a few seconds, which is enough for white noise but not for bias instability (hundreds
of seconds), so the in-run bias model and the extra driving-vibration noise of ``fusion.kf.ImuNoise``
stay as they are.

``still_span`` finds the standstill around a given time (the navigator's alignment at rest: the logger's
start) from the IMU; ``identify`` turns its samples into an ``ImuNoise``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fusion.kf import ImuNoise

Array = NDArray[np.float64]
BLOCK = 0.25  # s: block means compared to tell rest from motion
SPREADS = 8.0  # a block mean this many of the stop's own spreads from its mean is motion
# The least spread counted: a quiet sensor's block means barely move, and a wandering bias or an idling
# engine moves them further over a minute than over the seconds the spread is taken from; a car that sets
# off moves them by far more (and GPS sees it move).
ACCEL_FLOOR = 0.02  # m/s^2
GYRO_FLOOR = math.radians(0.05)  # rad/s
REFERENCE = 4.0  # s: the blocks that set the stop's mean and spread, those that end at the alignment
MIN_SECONDS = 8.0  # a shorter stop gives no white-noise figure worth trusting
MIN_TAU, MAX_TAU = 0.1, 1.0  # s: the cluster times the white noise is read from: past an engine's lines
# of tens of Hz, which a car's IMU shows at idle (their Allan deviation falls as 1 / tau), and before the
# bias instability's floor (hundreds of seconds for these sensors)


@dataclass(frozen=True)
class Identified:
    """What one standstill gave: its span (s), the per-axis white-noise densities (accelerometers
    m/s/sqrt(s), gyros rad/sqrt(s); sensor axes), the vibration beyond them (m/s^2, rad/s: an idling
    engine's) and the ``ImuNoise`` made from the densities."""

    start: float
    end: float
    accel_vrw: tuple[float, float, float]
    gyro_arw: tuple[float, float, float]
    accel_vibration: tuple[float, float, float]
    gyro_vibration: tuple[float, float, float]
    noise: ImuNoise

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready, in the units of datasheets: m/s/sqrt(h) and deg/sqrt(h)."""
        h = math.sqrt(3600.0)
        return {"start": self.start, "end": self.end, "seconds": self.end - self.start,
                "accel_vrw_m_s_sqrt_h": [v * h for v in self.accel_vrw],
                "gyro_arw_deg_sqrt_h": [math.degrees(v) * h for v in self.gyro_arw],
                "accel_vibration_m_s2": list(self.accel_vibration),
                "gyro_vibration_deg_s": [math.degrees(v) for v in self.gyro_vibration]}


def still_span(t: Array, accel: Array, gyro: Array, at: float, rate: float, moving: float = math.inf,
               most: float | None = None) -> tuple[float, float] | None:
    """The standstill around ``at`` (s; the navigator's alignment at rest): the 0.25 s block means of the
    samples (``t`` (n,), ``accel`` and ``gyro`` (n, 3) at ``rate`` Hz) over the ``REFERENCE`` s before
    ``at`` (where the aligner found the accelerometers steady; the nearest blocks when the record begins
    later) set the stop's mean and spread (at least the floors), and the stop runs back and forward
    from ``at`` while every block mean stays within ``SPREADS`` spreads of that mean (a car setting off,
    turning or braking moves its block means by many spreads), and not past ``moving`` (s; when GPS
    first saw the vehicle move). None when it is shorter than ``MIN_SECONDS``, or (``most``) when the
    reference blocks spread more than ``most`` times the floors: a vehicle that was not at rest there."""
    n = max(1, round(BLOCK * rate))
    blocks = len(t) // n
    if blocks < 4:
        return None
    tb = t[:blocks * n].reshape(blocks, n)
    a = accel[:blocks * n].reshape(blocks, n, 3).mean(axis=1)
    g = gyro[:blocks * n].reshape(blocks, n, 3).mean(axis=1)
    mid = tb.mean(axis=1)
    ref = np.flatnonzero((mid >= at - REFERENCE) & (mid <= at))
    if len(ref) < REFERENCE / BLOCK / 2:
        ref = np.sort(np.argsort(np.abs(mid - at))[:round(REFERENCE / BLOCK)])
    x = np.hstack([a, g])
    centre = x[ref].mean(axis=0)
    floor = np.r_[[ACCEL_FLOOR] * 3, [GYRO_FLOOR] * 3]
    spread = np.maximum(x[ref].std(axis=0, ddof=1) if len(ref) > 1 else floor, floor)
    if most is not None and np.any(spread > most * floor):
        return None
    still = np.all(np.abs(x - centre) < SPREADS * spread, axis=1) & (tb[:, -1] < moving)
    k = int(ref[-1])
    if not still[k]:
        return None
    lo, hi = k, k
    while lo > 0 and still[lo - 1]:
        lo -= 1
    while hi + 1 < blocks and still[hi + 1]:
        hi += 1
    span = (float(tb[lo, 0]), float(tb[hi, -1]))
    return span if span[1] - span[0] >= MIN_SECONDS else None


def allan(x: Array, rate: float) -> tuple[Array, Array]:
    """Overlapping Allan deviation of rate samples ``x`` (n, k) at ``rate`` Hz, at cluster times of one
    sample and each doubling up to a quarter of the record: (tau (m,) s, deviation (m, k))."""
    dt = 1.0 / rate
    theta = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x - x.mean(axis=0), axis=0) * dt])
    taus, devs = [], []
    m = 1
    while 4 * m <= len(x):
        d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[:-2 * m]
        taus.append(m * dt)
        devs.append(np.sqrt(np.mean(d * d, axis=0) / (2.0 * (m * dt) ** 2)))
        m *= 2
    return np.array(taus), np.array(devs)


def white_noise(x: Array, rate: float) -> Array:
    """Per column, the white-noise density (unit * sqrt(s)) of rate samples ``x`` (n, k) at ``rate`` Hz:
    the Allan deviation times sqrt(tau), its median over cluster times from ``MIN_TAU`` to ``MAX_TAU``,
    where white noise dominates a MEMS sensor's curve."""
    tau, adev = allan(x, rate)
    used = (tau >= MIN_TAU) & (tau <= MAX_TAU)
    if not np.any(used):
        used = tau <= MAX_TAU
    return np.median(adev[used] * np.sqrt(tau[used])[:, None], axis=0)


def vibration(x: Array, rate: float, white: Array) -> Array:
    """Per column, what the samples ``x`` spread beyond their white noise ``white`` (unit * sqrt(s)) at
    ``rate`` Hz: the root of the sample variance less the white noise's, in the samples' unit."""
    return np.sqrt(np.maximum(x.var(axis=0) - white**2 * rate, 0.0))


def identify(t: Array, accel: Array, gyro: Array, span: tuple[float, float], rate: float,
             base: ImuNoise | None = None) -> Identified:
    """The noise of the samples inside ``span``: ``base`` (default the IMU-440's) with its white-noise
    densities replaced by the identified ones (the largest axis of each triad: one figure per triad in
    the filter's Q)."""
    inside = (t >= span[0]) & (t <= span[1])
    vrw = white_noise(accel[inside], rate)
    arw = white_noise(gyro[inside], rate)
    noise = dataclasses.replace(base or ImuNoise(), accel_vrw=float(vrw.max()), gyro_arw=float(arw.max()))
    return Identified(span[0], span[1], _three(vrw), _three(arw), _three(vibration(accel[inside], rate, vrw)),
                      _three(vibration(gyro[inside], rate, arw)), noise)


def _three(v: Array) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


MOVING = 0.5  # m/s: a GPS fix this fast ends a standstill
KEEP = 120.0  # s of IMU samples kept for the next identification
LONGEST = 60.0  # s: a stop this long is identified without waiting for its end
# Where no fix says the vehicle is at rest (the logger's start, before the receiver's first fix), the IMU
# alone must: its first seconds' block means may spread at most this many times the floors (an IMU-440 at
# rest spreads about twice them, a car driving off many more)
CALM = 10.0
EDGE = 2.0  # s left out at each end of a stop: the last of a braking and the first of a setting off


class StandstillNoise:
    """The noise identified at every standstill of a drive, live: the IMU samples of the last ``KEEP`` s
    are kept; a stop is what the GPS fixes say (horizontal speed at most ``MOVING``), and when it ends
    (a fix that moves) or has lasted ``LONGEST`` s, its span is found in the samples (``still_span``
    around its last still fix, not past the fix that moved) and identified (``identify`` over ``base``).
    Each result is appended to ``found``; ``fix`` returns it so that its owner can set the filter's
    process noise from it. A stop too short or too shaken (an engine revving, people getting in) gives
    nothing, and the noise stays as it was."""

    def __init__(self, rate: float, base: ImuNoise | None = None) -> None:
        self.rate = rate
        self.base = base or ImuNoise()
        self.found: list[Identified] = []
        self._t: list[float] = []
        self._x: list[tuple[float, ...]] = []
        self._stop: float | None = -math.inf  # the current stop's first still fix (-inf: the start)
        self._last_still = -math.inf  # the current stop's latest (-inf: none yet)
        self._done = False  # the current stop has been identified

    def imu(self, t: float, accel: tuple[float, float, float], gyro: tuple[float, float, float]) -> None:
        self._t.append(t)
        self._x.append((*accel, *gyro))
        if len(self._t) > 2 * KEEP * self.rate:  # trimmed in halves: amortised O(1) per sample
            keep = int(KEEP * self.rate)
            del self._t[:-keep], self._x[:-keep]

    def fix(self, t: float, speed: float) -> Identified | None:
        """A GPS fix at ``t`` (s) with horizontal ``speed`` (m/s); the noise of a stop it ends, or None."""
        if speed <= MOVING:
            if self._stop is None:
                self._stop, self._done = t, False
            elif self._stop == -math.inf and self._t:
                self._stop = self._t[0]  # the start's stop runs from the first sample
            self._last_still = t
            if not self._done and t - self._stop >= LONGEST:
                self._done = True
                return self._identify(t, math.inf)
            return None
        found = None
        if self._stop is not None and not self._done:
            found = self._identify(self._last_still, t)
        self._stop = None
        return found

    def finish(self) -> Identified | None:
        """The end of the data: the stop in progress, if it has not been identified yet."""
        if self._stop is None or self._done:
            return None
        self._done = True
        return self._identify(self._last_still, math.inf)

    def _identify(self, at: float, moving: float) -> Identified | None:
        if len(self._t) < 4:
            return None
        t = np.array(self._t)
        x = np.array(self._x)
        most = None
        if at == -math.inf:  # no fix at rest: the IMU's first seconds, if calm, are the reference
            at, most = float(t[0]) + REFERENCE + BLOCK, CALM
        span = still_span(t, x[:, :3], x[:, 3:], at, self.rate, moving, most)
        if span is None:
            return None
        span = (span[0] + (EDGE if span[0] > t[0] else 0.0), span[1] - EDGE)
        if span[1] - span[0] < MIN_SECONDS:
            return None
        found = identify(t, x[:, :3], x[:, 3:], span, self.rate, self.base)
        self.found.append(found)
        return found
