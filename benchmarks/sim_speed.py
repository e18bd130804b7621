"""Simulation speed: simulated seconds per wall second for a whole scenario, truth + IMU + GPS + compass
+ the devices' bytes.

    python benchmarks/sim_speed.py [--scenario suburban] [--rate 100] [--runs 3]

Prints each stage's wall time (best of ``--runs``), among them the simulated firmware turning the
samples into the three byte streams (``streams.assemble``: S1 at 100 Hz, #20 at 1 Hz, $HCHDM at 10 Hz),
the total and the end-to-end ``streams.drive`` as simulated seconds per wall second (the
ratio to real time, which a HIL feed needs to beat), and, side by side on the same machine, the
simplest possible IMU simulation, white noise added to the truth's six channels, as the floor: the
ratio says how much the full error model (flicker, Gauss-Markov, fGn vibration, engine harmonics,
temperature, quantisation) costs over it.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from firmware_sim.compass_model import compass_headings
from firmware_sim.errors import imu_output
from firmware_sim.gps_model import gps_fixes
from firmware_sim.segments import load_scenario
from firmware_sim.streams import assemble, drive, solution
from firmware_sim.trajectory import generate


def best(fn: Callable[[], object], runs: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="suburban")
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    scenario = load_scenario(args.scenario)

    t_truth, truth = best(lambda: generate(scenario, args.rate), args.runs)
    t_imu, imu = best(lambda: imu_output(truth, seed=1), args.runs)
    t_gps, gps = best(lambda: gps_fixes(truth, seed=1), args.runs)
    t_cmp, compass = best(lambda: compass_headings(truth, seed=1), args.runs)
    t_bytes, sim_drive = best(lambda: assemble(solution(truth), imu, gps, compass, scenario.start.utc, {}),
                              args.runs)
    t_drive, _ = best(lambda: drive(scenario, seed=1), args.runs)

    def white_only() -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng(1)
        f, w = truth.sensor_axes()
        return f + rng.standard_normal(f.shape) * 0.1, w + rng.standard_normal(w.shape) * 0.01

    t_white, _ = best(white_only, args.runs)
    sim = truth.t[-1]
    total = t_truth + t_imu + t_gps + t_cmp + t_bytes
    n_bytes = sum(len(b) for s in sim_drive.streams.values() for _, b in s)
    print(f"{scenario.name}: {sim:.0f} s simulated, {len(truth.t)} samples at {args.rate:g} Hz, "
          f"{n_bytes / 1e6:.1f} MB of device bytes")
    for name, t in (("truth", t_truth), ("imu errors", t_imu), ("gps", t_gps), ("compass", t_cmp),
                    ("bytes", t_bytes)):
        print(f"  {name:<11} {t * 1e3:8.1f} ms   {sim / t:10.0f} x real time")
    print(f"  {'total':<11} {total * 1e3:8.1f} ms   {sim / total:10.0f} simulated s per wall s")
    print(f"  {'drive()':<11} {t_drive * 1e3:8.1f} ms   {sim / t_drive:10.0f} simulated s per wall s "
          "(end to end, bytes included)")
    print(f"  baseline: white noise on the truth {t_white * 1e3:.1f} ms; full error model / baseline = "
          f"{t_imu / t_white:.1f}x the time")


if __name__ == "__main__":
    main()
