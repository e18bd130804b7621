"""Which of the IMU's errors make the outage error, and which of them a learner could take away.

    OPENBLAS_NUM_THREADS=1 python benchmarks/error_sources.py [--seed 1] [--count 8] [--methods kf,...]

The suburban drive of unit ``--seed`` (same trajectory, GPS and compass draws every time), with the
IMU-440 model (``firmware_sim.errors.IMU440``) as simulated and with its error sources switched off in
turn; ``--count`` outages of 45 s (``fusion.outages.auto_outages``) through ``fusion.outages.evaluate``,
as ``hybrid_tables.py`` places and runs them.
Every other draw stays as it was (each source draws from its own stream), so a row differs from the
first only by the sources it removes.

Methods: ``kf``; ``kf-nhc`` (the vehicle constraints, no learner); ``lssvm-narx-kf`` as registered
(guarded, delta P_E learned in the window's axes: ``fusion.hybrid.HybridConfig``); and unguarded, as the
paper runs it, in the paper's east-north-up axes (``/paper``) and in the window's axes (``/window``).

A learner can only take away the part of delta P_E that repeats from window to window. White noise
(angle and velocity random walk) integrates into a position error that does not; the rows without it
show what the systematic errors leave, and whether the learner then beats the KF. The perfect IMU's row
is the floor the GPS's own error at the outage's start and KF1's hand-over set, whatever the IMU.
Prints mean RMS (m) per variant and method, and each as a fraction of the KF's.
"""

from __future__ import annotations

import argparse
import math
import os

from hybrid_tables import evaluate as mean_rms  # the benchmark beside this one (run as a script from here)
from hybrid_tables import method_list

from firmware_sim.errors import IMU440, ImuModel
from firmware_sim.streams import drive
from fusion import hybrid
from fusion import methods as registry

SYSTEMATIC = ("bias_instability", "gm_sigma", "turn_on_bias", "scale_factor", "misalignment", "temp_coeff")


def off(*fields: str, vibration: bool = True) -> ImuModel:
    """IMU440 with ``fields`` of both triads zeroed (and without vibration unless ``vibration``)."""
    zero = {f: 0.0 for f in fields}
    return IMU440.replace(gyro=zero, accel=zero, **({} if vibration else {"vibration": None}))


VARIANTS: dict[str, ImuModel] = {
    "IMU-440 as simulated": IMU440,
    "no vibration": off(vibration=False),
    "no white noise, no vibration": off("random_walk", vibration=False),
    "no white noise, vibration, flicker": off("random_walk", "bias_instability", vibration=False),
    "white noise only": off(*SYSTEMATIC, vibration=False),
    "perfect IMU (quantised)": off("random_walk", *SYSTEMATIC, vibration=False),
}
METHODS = ("kf", "kf-nhc", "lssvm-narx-kf", "lssvm-narx-kf/paper", "lssvm-narx-kf/window")


def register_unguarded() -> None:
    """``lssvm-narx-kf/paper`` and ``/window``: always predict, in ENU or in the window's axes."""
    for suffix, frame in (("paper", "enu"), ("window", "window")):
        config = hybrid.HybridConfig(guard=None, frame=frame)
        registry.register(f"lssvm-narx-kf/{suffix}",
                           lambda c, h=config: hybrid.method_parts("lssvm-narx-kf", c, h))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--count", type=int, default=8)
    p.add_argument("--methods", default=",".join(METHODS))
    args = p.parse_args()
    register_unguarded()
    methods = method_list(args.methods)
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; suburban, seed "
          f"{args.seed}, {args.count} outages of 45 s; mean RMS (m), and / KF\n")
    width = max(*(len(m) for m in methods), len("00.0 (0.00)")) + 2  # a cell: mean RMS and its / KF
    print(f"{'IMU':<36}" + "".join(f"{m:>{width}}" for m in methods))
    for name, model in VARIANTS.items():
        rms = mean_rms(name, drive("suburban", seed=args.seed, imu_model=model), methods, args.count, True)
        kf = rms.get("kf", math.nan)
        print(f"{name:<36}" + "".join(f"{rms[m]:>{width - 7}.1f} ({rms[m] / kf:4.2f})" for m in methods),
              flush=True)


if __name__ == "__main__":
    main()
