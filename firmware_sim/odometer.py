"""The vehicle's wheel-based speed as its brake controller puts it on the CAN bus: J1939 CCVS1 (PGN 65265,
SPN 84, 1/256 km/h) at 10 Hz, with the errors of a real wheel-speed signal.

- Scale factor: the speed is wheel revolutions times the rolling circumference the controller was set
  up with; a real tyre's differs by its wear, pressure and load, a few per cent, fixed for one unit.
- Latency: the controller filters the tooth periods and sends on its own schedule, so a message tells
  the speed of 20-80 ms before it is sent (one unit's figure, fixed).
- Quantisation: 1/256 km/h, the signal's resolution.
- Zero below about 2 km/h: too few teeth pass in a measuring period to tell a speed.
- Wheel slip: a tyre carries a longitudinal force by slipping, in proportion to the acceleration up to
  a point and much faster beyond it (hard acceleration spins the driven wheels ahead of the road, hard
  braking holds them back).
- A little white noise (tooth spacing, vibration of the wheel speed sensor).

``wheel_speeds(truth, model, seed)`` samples one unit (its scale factor, latency and send phase drawn
from ``seed``) over a drive; ``messages`` turns those into the CAN frames the logger would record on
``/can/raw``. The figures marked [ASSUMPTION] are not from a datasheet.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from drivers import j1939
from drivers.frames import MessageFrame
from drivers.j1939.codec import device_name
from firmware_sim.trajectory import Truth

Array = NDArray[np.float64]
KMH = 1.0 / 3.6
G = 9.80665


@dataclass(frozen=True)
class OdometerModel:
    """A wheel-speed signal's errors. Speeds in m/s, times in s, accelerations in m/s^2.

    ``scale``: the scale factor is drawn uniformly within +-``scale`` [ASSUMPTION: a few per cent, tyre
    wear and pressure]; ``latency``: drawn uniformly in this range; ``cutoff``: below it the signal reads
    0; ``slip_per_accel``: slip ratio per m/s^2 of longitudinal acceleration [ASSUMPTION: a tyre's
    longitudinal stiffness of about 20 times its load]; ``hard``: beyond this acceleration slip grows
    ``hard_slip_per_accel`` per m/s^2 more [ASSUMPTION]; ``noise``: white, 1-sigma per message
    [ASSUMPTION]; ``source``: the sender's J1939 address (0x0B, brakes - system controller)."""

    rate: float = 10.0
    scale: float = 0.03
    latency: tuple[float, float] = (0.020, 0.080)
    cutoff: float = 2.0 * KMH
    quantum: float = KMH / 256.0
    slip_per_accel: float = 1.0 / (20.0 * G)
    hard: float = 2.5
    hard_slip_per_accel: float = 0.02
    noise: float = 0.02
    source: int = 0x0B


ODOMETER = OdometerModel()


@dataclass(frozen=True)
class WheelSpeeds:
    """One unit's signal over a drive: send times ``t`` (s) and ``speed`` (m/s, as sent), and the unit's
    own ``scale_factor`` (measured / true - 1 without slip) and ``latency`` (s)."""

    t: Array
    speed: Array
    scale_factor: float
    latency: float
    model: OdometerModel

    def metadata(self) -> dict[str, Any]:
        """What was simulated, for the capture's metadata (JSON-ready)."""
        m = asdict(self.model)
        return {"signal": "J1939 CCVS1 (PGN 65265) SPN 84 wheel-based vehicle speed",
                "rate_hz": m["rate"], "source_address": m["source"],
                "scale_factor": self.scale_factor, "latency_s": self.latency,
                "quantum_kmh": 1.0 / 256.0, "cutoff_kmh": m["cutoff"] / KMH, "noise_mps": m["noise"],
                "slip_per_accel": m["slip_per_accel"], "hard_accel": m["hard"],
                "hard_slip_per_accel": m["hard_slip_per_accel"],
                "scale_range": m["scale"], "latency_range_s": list(m["latency"])}


def slip(accel: Array, model: OdometerModel = ODOMETER) -> Array:
    """Slip ratio (wheel speed / road speed - 1) at longitudinal acceleration ``accel`` (m/s^2)."""
    a = np.asarray(accel, dtype=np.float64)
    beyond = np.maximum(np.abs(a) - model.hard, 0.0)
    return model.slip_per_accel * a + np.sign(a) * model.hard_slip_per_accel * beyond


def wheel_speeds(truth: Truth, model: OdometerModel = ODOMETER, seed: int = 0) -> WheelSpeeds:
    """The unit ``seed``'s wheel-speed messages over ``truth`` (its speed along the route)."""
    rng = np.random.default_rng(seed)
    scale = float(rng.uniform(-model.scale, model.scale))
    latency = float(rng.uniform(*model.latency))
    phase = float(rng.uniform(0.0, 1.0 / model.rate))
    t_end = float(truth.t[-1])
    t = np.arange(phase, t_end + 1e-9, 1.0 / model.rate)
    t = t[t - latency >= truth.t[0]]
    accel = np.gradient(truth.speed, truth.t)
    when = t - latency
    v = np.interp(when, truth.t, truth.speed)
    a = np.interp(when, truth.t, accel)
    measured = (1.0 + scale) * (1.0 + slip(a, model)) * v + rng.normal(0.0, model.noise, len(t))
    measured = np.round(np.maximum(measured, 0.0) / model.quantum) * model.quantum
    measured[v < model.cutoff] = 0.0
    return WheelSpeeds(t, measured, scale, latency, model)


def messages(w: WheelSpeeds) -> list[tuple[float, can.Message]]:
    """The CCVS1 frames of a signal, (t, message) in time order, as the bus carries them."""
    device = device_name(w.model.source)
    return [(t, j1939.encode(MessageFrame(device, "CCVS1", t, {"wheel_speed": v})))
            for t, v in zip(w.t.tolist(), w.speed.tolist(), strict=True)]
