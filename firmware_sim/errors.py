"""MEMS IMU error model at IMU-440CA-200 grade: what the unit reports, in its own axes, along a truth.

Per triad (3 gyros, 3 accelerometers), in the order applied::

    y = saturate(quantise((I + S + M) x + b0 + b_flicker + b_gm + k_T (T - T_cal) + w + v))

x: true rate or specific force in sensor axes; S: scale factor errors; M: misalignment (off-diagonal); b0:
turn-on bias; b_flicker: bias instability (1/f noise); b_gm: first-order Gauss-Markov drift (the paper's eq.
5); k_T: temperature coefficient; w: white noise (angle / velocity random walk); v: vibration
(``vibration.py``). Quantisation to the S1 packet's resolution (docs/devices.md#imu-440-payloads-and-scales),
saturation at the part's physical range (+-200 deg/s, +-4 g).

Figures (``IMU440``): [DATASHEET] = Crossbow IMU440 datasheet 6020-0090-02 as used by GAVLab's IMU440
noise model (ARW < 4.5 deg/sqrt(h), VRW < 1 m/s/sqrt(h), bias limits 0.75 deg/s and 15 mg, scale factor
1 %), correlation times 800 s / 600 s from the same model; [S1] = packet resolution; everything else an
[ASSUMPTION] typical of the 440 series and marked so. Unit-to-unit quantities are 1-sigma spreads, drawn
once per seed; a datasheet limit is taken as 3 sigma.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.signal import lfilter

from drivers.frames import IMU_DTYPE
from firmware_sim.allan import BIAS_INSTABILITY_FACTOR
from firmware_sim.trajectory import BODY_TO_SENSOR, Truth
from firmware_sim.vibration import VibrationModel, vibration

Array = NDArray[np.float64]
G = 9.80665  # m/s^2 per g, as the S1 scaling uses it
DEG = math.pi / 180.0
HOUR = 3600.0
ACCEL_RESOLUTION = 20.0 / 2**16 * G  # m/s^2 per count [S1]
RATE_RESOLUTION = 7.0 * math.pi / 2**16  # rad/s per count [S1]
TEMP_RESOLUTION = 200.0 / 2**16  # deg C per count [S1]
# Flicker noise as a sum of equal-variance Gauss-Markov processes, two per decade of correlation time:
# the Allan deviation is flat (within a few %) from about 10 s to 1e5 s.
_FLICKER_TAUS = np.geomspace(2.0, 2e5, 11)


@dataclass(frozen=True)
class TriadErrors:
    """Errors of three like sensors, in the unit q of what they sense (rad/s or m/s^2).

    ``random_walk`` is the white-noise density (q sqrt(s): rad/sqrt(s) or m/s/sqrt(s)); ``bias_instability``
    the flicker floor B (q; Allan deviation floor 0.664 B); ``gm_sigma`` / ``gm_tau`` the steady standard
    deviation (q) and correlation time (s) of the Gauss-Markov drift; ``turn_on_bias`` (q),
    ``scale_factor`` (fraction), ``misalignment`` (rad, each off-diagonal term) and ``temp_coeff`` (q per
    deg C) are unit-to-unit 1-sigma spreads.
    """

    full_scale: float
    resolution: float
    random_walk: float
    bias_instability: float
    gm_sigma: float
    gm_tau: float
    turn_on_bias: float
    scale_factor: float
    misalignment: float
    temp_coeff: float


@dataclass(frozen=True)
class Thermal:
    """Board temperature (deg C): ``ambient`` plus self-heating that settles with time constant
    ``warm_up`` (s), plus a slow Gauss-Markov wander; biases drift with the distance from the factory
    calibration temperature. ``rate_offsets``: each gyro's temperature above the board's. [ASSUMPTION]"""

    ambient: float = 20.0
    self_heating: float = 12.0
    warm_up: float = 900.0
    wander_sigma: float = 0.5
    wander_tau: float = 1800.0
    calibration: float = 25.0
    rate_offsets: tuple[float, float, float] = (0.4, -0.3, 0.2)


@dataclass(frozen=True)
class ImuModel:
    """A complete IMU: two triads, temperature, vibration (``None``: a lab bench), whether to quantise
    to the S1 resolution, and the body -> sensor rotation (default IMU-440: forward, right, down)."""

    gyro: TriadErrors
    accel: TriadErrors
    thermal: Thermal = field(default_factory=Thermal)
    vibration: VibrationModel | None = field(default_factory=VibrationModel)
    quantize: bool = True
    body_to_sensor: tuple[tuple[float, ...], ...] = tuple(map(tuple, BODY_TO_SENSOR))

    def replace(self, **changes: object) -> ImuModel:
        """A copy with fields changed; ``gyro={...}``/``accel={...}`` change fields of that triad."""
        for triad in ("gyro", "accel"):
            if isinstance(changes.get(triad), dict):
                changes[triad] = dataclasses.replace(getattr(self, triad), **changes[triad])
        return dataclasses.replace(self, **changes)


IMU440 = ImuModel(
    gyro=TriadErrors(
        full_scale=200.0 * DEG,  # [DATASHEET]
        resolution=RATE_RESOLUTION,  # [S1]
        random_walk=4.5 * DEG / math.sqrt(HOUR),  # [DATASHEET] 4.5 deg/sqrt(h)
        bias_instability=10.0 * DEG / HOUR,  # [ASSUMPTION] 10 deg/h, the 440 class's in-run figure
        gm_sigma=0.003 * DEG,  # [ASSUMPTION] about 11 deg/h of slow drift
        gm_tau=800.0,  # GAVLab
        turn_on_bias=0.25 * DEG,  # [DATASHEET] 0.75 deg/s limit as 3 sigma
        scale_factor=0.01 / 3,  # [DATASHEET] 1 % as 3 sigma
        misalignment=0.05 * DEG,  # [ASSUMPTION]
        temp_coeff=0.003 * DEG,  # [ASSUMPTION] residual after the factory's temperature calibration
    ),
    accel=TriadErrors(
        full_scale=4.0 * G,  # [DATASHEET]
        resolution=ACCEL_RESOLUTION,  # [S1]
        random_walk=1.0 / math.sqrt(HOUR),  # [DATASHEET] 1 m/s/sqrt(h)
        bias_instability=1e-3 * G,  # [ASSUMPTION] 1 mg
        gm_sigma=0.5e-3 * G,  # [ASSUMPTION] 0.5 mg
        gm_tau=600.0,  # GAVLab
        turn_on_bias=5e-3 * G,  # [DATASHEET] 15 mg limit as 3 sigma
        scale_factor=0.01 / 3,  # [DATASHEET] 1 % as 3 sigma
        misalignment=0.05 * DEG,  # [ASSUMPTION]
        temp_coeff=0.1e-3 * G,  # [ASSUMPTION] 0.1 mg per deg C
    ),
)


@dataclass(frozen=True)
class ImuSamples:
    """What the IMU reports at each truth sample: ``accel`` (m/s^2) and ``gyro`` (rad/s) in sensor axes,
    board ``temperature`` and the three gyro temperatures ``rate_temperature`` (deg C); ``saturated``
    marks samples where any axis hit the physical range."""

    t: Array
    accel: Array
    gyro: Array
    temperature: Array
    rate_temperature: Array
    saturated: NDArray[np.bool_]

    def to_array(self) -> np.ndarray:
        """The samples as the frames' batch layout (``drivers.frames.IMU_DTYPE``), ``seq`` = index."""
        out = np.zeros(len(self.t), IMU_DTYPE)
        out["t"], out["accel"], out["gyro"] = self.t, self.accel, self.gyro
        out["temperature"], out["seq"] = self.temperature, np.arange(len(self.t))
        return out


def gauss_markov(n: int, dt: float, sigma: float, tau: float, rng: np.random.Generator, columns: int = 3
                 ) -> Array:
    """First-order Gauss-Markov process, the paper's eq. (5) eps(k) = (1 - beta dt) eps(k-1) + noise with
    beta = 1 / tau, discretised exactly (exp(-dt / tau)) so it holds at any dt; steady standard deviation
    ``sigma``, started in its steady state. ``(n, columns)``."""
    if sigma == 0.0:
        return np.zeros((n, columns))
    phi = math.exp(-dt / tau)
    w = rng.standard_normal((n, columns)) * (sigma * math.sqrt(1.0 - phi * phi))
    w[0] = rng.standard_normal(columns) * sigma
    return lfilter([1.0], [1.0, -phi], w, axis=0)


def _gm_allan_variance(tau: Array, corr: float) -> Array:
    """Allan variance of a unit-variance Gauss-Markov process with correlation time ``corr``."""
    x = tau / corr
    return 2.0 / x * (1.0 - (3.0 - 4.0 * np.exp(-x) + np.exp(-2.0 * x)) / (2.0 * x))


# Each of the flicker's Gauss-Markov terms has variance _FLICKER_SCALE * B^2, so that the Allan
# deviation's mean over the flat band is 0.664 B.
_band = np.geomspace(20.0, 2e4, 61)
_FLICKER_SCALE = (BIAS_INSTABILITY_FACTOR / np.mean(np.sqrt(
    sum(_gm_allan_variance(_band, c) for c in _FLICKER_TAUS)))) ** 2


def flicker(n: int, dt: float, bias_instability: float, rng: np.random.Generator, columns: int = 3
            ) -> Array:
    """Bias instability: 1/f noise whose Allan deviation floor is 0.664 ``bias_instability``."""
    if bias_instability == 0.0:
        return np.zeros((n, columns))
    sigma = bias_instability * math.sqrt(_FLICKER_SCALE)
    return sum(gauss_markov(n, dt, sigma, c, rng, columns) for c in _FLICKER_TAUS)


def board_temperature(t: Array, thermal: Thermal, rng: np.random.Generator) -> Array:
    """Board temperature (deg C) at times ``t`` (s from power-on)."""
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    wander = gauss_markov(len(t), dt, thermal.wander_sigma, thermal.wander_tau, rng, 1)[:, 0]
    return thermal.ambient + thermal.self_heating * (1.0 - np.exp(-t / thermal.warm_up)) + wander


def _triad(x: Array, e: TriadErrors, dtemp: Array, dt: float, vib: Array, quantize: bool,
           rngs: list[np.random.Generator]) -> tuple[Array, NDArray[np.bool_]]:
    unit, white, flick, drift = rngs
    n = len(x)
    b0 = unit.standard_normal(3) * e.turn_on_bias
    m = np.eye(3) + np.diag(unit.standard_normal(3) * e.scale_factor)
    m += (unit.standard_normal((3, 3)) * e.misalignment) * (1.0 - np.eye(3))
    k_t = unit.standard_normal(3) * e.temp_coeff
    y = x @ m.T + b0 + k_t * dtemp[:, None]
    y += white.standard_normal((n, 3)) * (e.random_walk / math.sqrt(dt))
    y += flicker(n, dt, e.bias_instability, flick)
    y += gauss_markov(n, dt, e.gm_sigma, e.gm_tau, drift)
    y += vib
    saturated = np.any(np.abs(y) > e.full_scale, axis=1)
    y = np.clip(y, -e.full_scale, e.full_scale)
    if quantize:
        y = np.round(y / e.resolution) * e.resolution
    return y, saturated


def imu_output(truth: Truth, model: ImuModel = IMU440, seed: int = 0) -> ImuSamples:
    """The IMU's reports along ``truth`` at the truth's rate; same seed, same arrays. Each error source
    draws from its own stream, so switching one off leaves the others' draws as they were."""
    c_bs = np.array(model.body_to_sensor)
    f_s, w_s = truth.sensor_axes(c_bs)
    dt = 1.0 / truth.rate
    n = len(truth.t)
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(10)]
    thermal_rng, vib_rng, streams = rngs[0], rngs[1], rngs[2:]
    temp = board_temperature(truth.t, model.thermal, thermal_rng)
    if model.vibration is None:
        vib_g = vib_a = np.zeros((n, 3))
    else:
        vib_g, vib_a = vibration(truth.speed, truth.rate, truth.scenario.vehicle, model.vibration, vib_rng)
    dtemp = temp - model.thermal.calibration
    gyro, sat_g = _triad(w_s, model.gyro, dtemp, dt, vib_g, model.quantize, streams[:4])
    accel, sat_a = _triad(f_s, model.accel, dtemp, dt, vib_a, model.quantize, streams[4:])
    rate_temp = temp[:, None] + np.array(model.thermal.rate_offsets)
    if model.quantize:
        temp = np.round(temp / TEMP_RESOLUTION) * TEMP_RESOLUTION
        rate_temp = np.round(rate_temp / TEMP_RESOLUTION) * TEMP_RESOLUTION
    return ImuSamples(truth.t, accel, gyro, temp, rate_temp, sat_g | sat_a)
