"""Fusion speed: microseconds per 20 Hz epoch of INS + KF1 + KF2/A-INS, numba kernels against their numpy
twin, and a one-hour urban-ring evaluation of ``kf`` as a multiple of real time.

    python benchmarks/fusion_speed.py [--scenario urban-ring] [--epochs 2000] [--twin-epochs 100]
                                      [--ukf-minutes 10]

Part 1 times the per-epoch numerical work (the INS and KF1 time update, the A-INS and KF2 time update,
and the measurement updates of one second averaged over its 20 epochs: one GPS, one compass update each
for KF1 and KF2) with the compiled kernels and with the same source run by the interpreter
(``fusion._twin_kernels``), for the KF and the UKF (whose time update runs the INS kernel for each of its
31 sigma points and the nominal state, per filter: the UKF row also says its cost as a multiple of the
KF's and per INS propagation); a hybrid method's epoch is this, a plain ``kf`` one runs INS + KF1 only
(nothing of a method without a corrector reads the A-INS and KF2, so the navigator runs none). Part 2
simulates the scenario, puts 8 automatic 45 s
outages in it and runs ``fusion.outages.evaluate`` for ``kf`` (the same ``Navigator.step`` as live),
reporting recorded seconds per wall second and microseconds per IMU frame, and the live path
(``Navigator.step`` frame by frame, SolutionFrames built) over the same frames, for ``kf`` and for ``ukf``
over the first ``--ukf-minutes`` of them. Times are this process's CPU time (the machine may be shared),
the evaluation's wall time and the load averages beside.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from types import ModuleType

import numpy as np

from drivers.frames import SOLUTION_DTYPE
from firmware_sim.compass_model import compass_headings
from firmware_sim.errors import imu_output
from firmware_sim.gps_model import gps_fixes
from firmware_sim.trajectory import generate
from fusion import _kf_kernels, _ukf_kernels
from fusion._twin_kernels import interpreted
from fusion.ins import IMU440_TO_BODY, nav_state
from fusion.kf import ImuNoise, initial_covariance
from fusion.navigator import NavConfig, Navigator, frames_from_arrays
from fusion.outages import auto_outages, evaluate

DEG = math.pi / 180.0


def epoch_cost(mod: ModuleType, epochs: int) -> float:
    """Microseconds per epoch of INS + KF1 and A-INS + KF2 time updates plus a twentieth of a second's
    measurement updates, with kernel module ``mod``."""
    noise = ImuNoise()
    rng = np.random.default_rng(0)
    nav = nav_state(0.55, 2.07, 20.0, (8.0, 12.0, 0.3), 0.02, -0.01, 0.6)
    p = initial_covariance(nav[0], nav[2], (3, 3, 3), (0.2, 0.2, 0.2), (1 * DEG, 1 * DEG, 3 * DEG), noise)
    filters = [(nav.copy(), np.zeros(15), p.copy()) for _ in range(2)]  # (INS, KF1), (A-INS, KF2)
    samples = np.column_stack([np.full(5, 0.01), rng.normal([0.3, 0.1, -9.8], 0.1, (5, 3)),
                               rng.normal(0.0, 0.02, (5, 3))])
    prev = samples[0, 1:].copy()
    qc = noise.qc()
    sigma = np.array([3, 3, 5, 0.05, 0.05, 0.1])
    t0 = time.process_time()
    for k in range(epochs):
        for n, x, pp in filters:
            mod.propagate(n, x, pp, samples, prev, IMU440_TO_BODY, qc, 600.0, 800.0)
        if k % 20 == 0:
            n, x, pp = filters[0]
            mod.gps_update(x, pp, n, n[0:6].copy(), sigma, math.inf)
            for n, x, pp in filters:
                mod.heading_update(x, pp, n, 0.6, 1 * DEG, math.inf)
    return (time.process_time() - t0) / epochs * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="urban-ring")
    ap.add_argument("--epochs", type=int, default=2000)
    ap.add_argument("--twin-epochs", type=int, default=100)
    ap.add_argument("--ukf-minutes", type=float, default=10.0)
    args = ap.parse_args()

    print("per 20 Hz epoch: INS + KF1, A-INS + KF2, updates of one second / 20")
    print(f"{'filter':8s} {'numba us':>10s} {'numpy twin us':>14s} {'ratio':>7s}")
    fast = {}
    for name, mod in (("kf", _kf_kernels), ("ukf", _ukf_kernels)):
        epoch_cost(mod, 5)  # compile (or load the cache) outside the timing
        fast[name] = min(epoch_cost(mod, args.epochs) for _ in range(3))
        slow = epoch_cost(interpreted(mod.__name__), args.twin_epochs)
        print(f"{name:8s} {fast[name]:10.1f} {slow:14.1f} {slow / fast[name]:7.1f}")
    ins_runs = 2 * (_ukf_kernels.M + 1)  # KF1 and KF2: each sigma point and the nominal INS
    print(f"ukf = {fast['ukf'] / fast['kf']:.1f} x kf; {fast['ukf'] / ins_runs:.1f} us per INS propagation "
          f"({ins_runs} per epoch), {fast['ukf'] / 500:.2f} % of a core at 20 Hz")

    truth = generate(args.scenario)
    fixes = gps_fixes(truth, seed=1)
    t0 = time.perf_counter()
    frames = list(frames_from_arrays(imu_output(truth, seed=1).to_array(), fixes.to_array(),
                                     compass_headings(truth, seed=1).to_array()))
    t_frames = time.perf_counter() - t0
    ta = np.zeros(len(truth.t), SOLUTION_DTYPE)
    ta["t"], ta["lat"], ta["lon"], ta["height"] = truth.t, truth.lat, truth.lon, truth.height
    starts = auto_outages(truth.t[-1], fixes.t[fixes.valid])
    config = NavConfig(declination=truth.scenario.start.declination)
    t0, c0 = time.perf_counter(), time.process_time()
    res = evaluate(frames, ta, starts, ("kf",), config=config)
    wall, t_eval = time.perf_counter() - t0, time.process_time() - c0
    n_imu = len(truth.t)
    print(f"\n{args.scenario}: {truth.t[-1] / 60:.1f} min, {n_imu} IMU frames, {len(frames)} frames "
          f"(simulating them: {t_frames:.1f} s)")
    print(f"evaluate kf with {len(starts)} outages: {t_eval:.2f} s CPU ({wall:.2f} s wall) = "
          f"{truth.t[-1] / t_eval:.0f}x real time, {t_eval / n_imu * 1e6:.1f} us per IMU frame; "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    nav = Navigator("kf", config)
    t0 = time.process_time()
    count = sum(len(nav.step(f)) for f in frames)
    t_step = time.process_time() - t0
    print(f"live path (Navigator.step, SolutionFrames, all GPS): {t_step:.2f} s = "
          f"{truth.t[-1] / t_step:.0f}x real time, {t_step / n_imu * 1e6:.1f} us per IMU frame, "
          f"{count} solutions")
    n_ukf = int(np.searchsorted([f.t for f in frames], frames[0].t + 60.0 * args.ukf_minutes))
    nav = Navigator("ukf", config)
    t0 = time.process_time()
    count = sum(len(nav.step(f)) for f in frames[:n_ukf])
    t_step = time.process_time() - t0
    seconds = frames[n_ukf - 1].t - frames[0].t
    print(f"live path, ukf, first {seconds / 60:.0f} min: {t_step:.2f} s = "
          f"{seconds / t_step:.0f}x real time, {count} solutions")
    print(f"{'start s':>8s} {'max m':>7s} {'rms m':>7s}")
    for o in res["outages"]:
        print(f"{o['start']:8.0f} {o['methods']['kf']['max']:7.1f} {o['methods']['kf']['rms']:7.1f}")
    print(f"{'mean':>8s} {res['mean']['kf']['max']:7.1f} {res['mean']['kf']['rms']:7.1f}")


if __name__ == "__main__":
    main()
