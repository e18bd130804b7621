"""Speed of the LSSVM-NARX/KF hybrid: training at the window sizes it uses, prediction per 1 Hz step, and a
whole evaluation of a one-hour capture as a multiple of real time (goal: 400x on one core).

    OPENBLAS_NUM_THREADS=1 python benchmarks/hybrid_speed.py [--seed 1] [--runs 3] [--skip-hour]

Training rows are the hybrid's own: NARX rows of the 45 s windows it committed over the simulated
suburban drive (``lssvm-narx-kf``), N = 45, 90, 135, 180 rows = 1..4 windows (``KEEP`` = 4).

- one fit: ``LSSVM(r, s).fit`` at the chosen settings (the final fit of a retrain);
- retrain: ``fusion.hybrid.select`` over its candidates, leave one window out, each scored by its
  recursive prediction (what the hybrid runs at the end of every window, once per 45 s);
- baseline beside them: ``LSSVM().fit``, the LSSVM's own exact fast 5-fold CV over its grid;
- prediction step: ``NarxTDL.predict`` with the model trained on 180 rows (one 1 Hz step of an outage).

The hour: the urban-ring scenario (one hour) with 8 outages of 45 s, ``fusion.outages.evaluate`` of
``eitf-lssvm-narx-kf``, beside ``kf`` over the same frames and the EITF stage alone over the same IMU
samples (one by one, as the live logger pushes them, and in blocks of ``BLOCK`` rows, as a batch run
between aiding frames can), each as simulated seconds per second of CPU time (this process's: the
machine may be shared), with the wall time and the load averages beside. Times are best of ``--runs``
(the hour: one run).
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np
from lssvm_speed import best_of as best  # the benchmark beside this one (run as a script from here)

from firmware_sim.streams import drive
from fusion import hybrid, navigator, outages
from fusion.imu_stage import DenoisingStage
from fusion.lssvm import LSSVM
from fusion.narx import NarxTDL


def hybrid_windows(seed: int) -> hybrid.TrainingSet:
    """The training windows the hybrid committed over the suburban drive (the last KEEP of them)."""
    d = drive("suburban", seed=seed, duration=700.0)
    frames = navigator.frames_from_arrays(d.imu.to_array(), d.gps.to_array(), d.compass.to_array())
    nav = navigator.Navigator("lssvm-narx-kf",
                              navigator.NavConfig(declination=math.radians(d.metadata["declination_deg"])))
    for f in frames:
        nav.step(f)
    return nav.parts.corrector.training


def training(seed: int, runs: int) -> None:
    windows = hybrid_windows(seed)
    cands = hybrid.CANDIDATES["lssvm"]
    print(f"{'rows':>5}{'one fit ms':>12}{'retrain ms':>12}{'LSSVM 5-fold CV ms':>20}{'CV / retrain':>14}")
    model = None
    for k in range(1, len(windows.windows) + 1):
        ts = hybrid.TrainingSet(k)
        for x, y in list(windows.windows)[-k:]:
            ts.add(x, y)
        x, y = ts.arrays()
        one = best(lambda x=x, y=y: LSSVM(**cands[4]).fit(x, y), runs)
        retrain = (best(lambda ts=ts: hybrid.select(ts, "lssvm", cands, 5), runs) if k >= hybrid.MIN_WINDOWS
                   else math.nan)  # with fewer windows select refuses at once
        cv = best(lambda x=x, y=y: LSSVM().fit(x, y), runs)
        print(f"{len(x):>5}{one * 1e3:>12.2f}{retrain * 1e3:>12.1f}{cv * 1e3:>20.1f}{cv / retrain:>14.2f}")
        model = LSSVM(**cands[4]).fit(x, y)
    tdl = NarxTDL()
    u = np.zeros(6)
    tdl.predict(u, 0.0, model)
    n = 2000
    t = time.perf_counter()
    for i in range(n):
        tdl.predict(u, float(i % 45), model)
    step = (time.perf_counter() - t) / n
    print(f"\nprediction step (TDL + LSSVM at {len(model.z_)} rows): {step * 1e6:.0f} us "
          f"= {step * 100:.4f} % of the 1 Hz budget")


BLOCK = 10  # IMU samples between two compass frames (100 and 10 Hz): the runs a batch navigator has


def hour(seed: int) -> None:
    d = drive("urban-ring", seed=seed)
    frames = list(navigator.frames_from_arrays(d.imu.to_array(), d.gps.to_array(), d.compass.to_array()))
    config = navigator.NavConfig(declination=math.radians(d.metadata["declination_deg"]))
    t0 = frames[0].t
    duration = frames[-1].t - t0
    starts = outages.auto_outages(duration, outages.gps_fix_times(frames) - t0, 45.0, 8)
    print(f"\nurban-ring: {duration:.0f} s of data, {len(starts)} outages of 45 s; load average {_load()}")
    print(f"{'run':<34}{'wall s':>9}{'cpu s':>9}{'x real time (cpu)':>19}")
    cpus = {}
    for m in ("kf", "eitf-lssvm-narx-kf"):
        t, c = time.perf_counter(), time.process_time()
        outages.evaluate(frames, d.truth, starts, [m], 45.0, config)
        wall, cpus[m] = time.perf_counter() - t, time.process_time() - c
        print(f"{'evaluate ' + m:<34}{wall:>9.1f}{cpus[m]:>9.1f}{duration / cpus[m]:>19.0f}")
    imu = d.imu
    stage = DenoisingStage("eitf")
    t, c = time.perf_counter(), time.process_time()
    for i in range(len(imu.t)):
        stage.push(imu.t[i], imu.accel[i], imu.gyro[i])
    stage.flush()
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    print(f"{'EITF stage alone (6 channels)':<34}{wall:>9.1f}{cpu:>9.1f}{duration / cpu:>19.0f}")
    rows = np.column_stack([imu.t, imu.accel, imu.gyro])
    stage = DenoisingStage("eitf")
    t1, c1 = time.perf_counter(), time.process_time()
    for k in range(0, len(rows), BLOCK):
        stage.push_rows(rows[k : k + BLOCK])
    stage.flush()
    print(f"{f'  the same in blocks of {BLOCK}':<34}{time.perf_counter() - t1:>9.1f}"
          f"{time.process_time() - c1:>9.1f}{duration / (time.process_time() - c1):>19.0f}")
    print(f"eitf-lssvm-narx-kf / kf CPU time: {cpus['eitf-lssvm-narx-kf'] / cpus['kf']:.1f}x; "
          f"EITF share of the hybrid's evaluation: {cpu / cpus['eitf-lssvm-narx-kf']:.0%}; "
          f"load average {_load()}")


def _load() -> str:
    """The 1, 5 and 15 minute load averages (the machine may be shared: CPU times are what compare)."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--skip-hour", action="store_true")
    args = p.parse_args()
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    training(args.seed, args.runs)
    if not args.skip_hour:
        hour(args.seed)


if __name__ == "__main__":
    main()
