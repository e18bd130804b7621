"""What the vehicle's wheel speed does in GPS outages: ``kf-nhc`` against ``kf-nhc-odo``, beside the floor.

    OPENBLAS_NUM_THREADS=1 python benchmarks/odometer_tables.py [--seeds 1,2,3,4,5] [--count 8] [--urban]

Per seed, the suburban drive of that unit (IMU-440, Superstar II, KVH C100 and the wheel speed of
``firmware_sim.odometer``, each from its own stream of the seed), ``--count`` outages of 45 s placed by
``fusion.outages.auto_outages`` as ``hybrid_tables.py`` places them, every method through
``fusion.outages.evaluate`` over the drive's frames in memory (the IMU, GPS and compass arrays as
``hybrid_tables.py`` makes them, and the wheel speed's CAN frames through the J1939 decoder).

Columns, mean over the outages (m):

- RMS of the horizontal error inside the outage, for ``kf-nhc`` and ``kf-nhc-odo``;
- growth: the error at the outage's end (its last solution before GPS is back) minus the error at its
  start, which is what the IMU and the wheel speed are responsible for (the error at the start is the
  GPS receiver's, handed over by KF1); a mean over outages, some of which end nearer the truth than
  they began;
- floor: ``kf-nhc`` on the same drive with a perfect IMU (only its quantisation left,
  ``error_sources.VARIANTS``): what the receiver's own error at the outage's start leaves whatever the
  IMU, the README's 4.5 m for seed 1; and ``kf-nhc-odo`` on that perfect IMU;
- k error: the scale factor the filter learned at the drive's end minus the simulated one (per cent).

``--urban``: also urban-ring seed 1 with its own tunnel and bridge outages, each stretched to 45 s.
"""

from __future__ import annotations

import argparse
import heapq
import math
import os
import time
from typing import Any

import numpy as np
from error_sources import VARIANTS  # the benchmark beside this one (run as a script from here)
from hybrid_tables import frames_of

from drivers import j1939
from firmware_sim.streams import Drive, drive
from fusion import navigator, outages

METHODS = ("kf-nhc", "kf-nhc-odo")
PERFECT = VARIANTS["perfect IMU (quantised)"]


def frames_with_wheel_speed(d: Drive) -> list:
    """The drive's IMU, GPS and compass frames (as ``hybrid_tables.py`` makes them) and its vehicle bus's
    frames through the J1939 decoder, merged in time order."""
    dec = j1939.Decoder()
    bus = [f for _, msg in d.bus for f in dec.feed_message(msg)]
    return list(heapq.merge(frames_of(d), bus, key=lambda f: f.t))


def growth(sol: np.ndarray, truth: np.ndarray, a: float, b: float) -> float:
    """Horizontal error (m) at the last solution of outage [a, b) minus at its first (the fix at b, when
    there is one, is the first GPS is back with)."""
    inside = np.flatnonzero((sol["t"] >= a) & (sol["t"] < b))
    if len(inside) == 0:
        return math.nan
    err = outages.horizontal_error(sol[[inside[0], inside[-1]]], truth)
    return float(err[1] - err[0])


def scores(d: Drive, methods: tuple[str, ...], count: int, real: bool = False) -> dict[str, dict[str, float]]:
    """Per method the mean RMS and mean growth (m) over the drive's outages, and for an ``-odo`` method
    the learned scale factor's error (%)."""
    frames = frames_with_wheel_speed(d)
    config = navigator.NavConfig(declination=math.radians(d.metadata.get("declination_deg", 0.0)))
    t0 = frames[0].t
    fixes = outages.gps_fix_times(frames) - t0
    if real:
        span = min(frames[-1].t, float(d.truth["t"][-1])) - t0
        found = [(s, n) for s, n in outages.real_outages(fixes, 45.0) if s + n <= span]
        starts, lengths = [s for s, _ in found], [n for _, n in found]
    else:
        starts = outages.auto_outages(frames[-1].t - t0, fixes, 45.0, count)
        lengths = [45.0] * len(starts)
    out: dict[str, dict[str, float]] = {}
    for m in methods:
        r = outages.evaluate(frames, d.truth, starts, [m], lengths, config, keep_solutions=True)
        sol = r["solutions"][m]
        g = [growth(sol, d.truth, t0 + s, t0 + s + n) for s, n in zip(starts, lengths, strict=True)]
        out[m] = {"rms": r["mean"][m]["rms"], "max": r["mean"][m]["max"], "growth": float(np.mean(g)),
                  "outages": len(starts)}
        if m.endswith("-odo"):
            k = learned_scale(frames, m, config)
            out[m]["k_error_pct"] = 100.0 * (k - d.metadata["odometer"]["scale_factor"])
    return out


def learned_scale(frames: list, method: str, config: navigator.NavConfig) -> float:
    """The scale factor ``method``'s navigator has learned at the end of ``frames`` (GPS throughout)."""
    nav = navigator.Navigator(method, config)
    for f in frames:
        nav._feed(f)  # as ``navigator.run`` does: the rows are not needed
        nav._rows.clear()
    corrector: Any = nav.parts.corrector
    return float(corrector.odometer.estimator.scale_factor)


def row(real: dict[str, dict[str, float]], floor: dict[str, dict[str, float]]) -> list[float]:
    """One table row: RMS of both methods, both floors, ODO / floor, both growths, the k error."""
    odo, nhc = real["kf-nhc-odo"], real["kf-nhc"]
    return [nhc["rms"], odo["rms"], floor["kf-nhc"]["rms"], floor["kf-nhc-odo"]["rms"],
            odo["rms"] / floor["kf-nhc"]["rms"], nhc["growth"], odo["growth"], odo["k_error_pct"]]


def cells(values: list[float] | np.ndarray, bold: bool = False) -> str:
    fmt = ["{:.1f}"] * 4 + ["{:.2f}", "{:+.1f}", "{:+.1f}", "{:+.3f}"]
    text = [f.format(v) for f, v in zip(fmt, values, strict=True)]
    return " | ".join(f"**{t}**" if bold and i < 7 else t for i, t in enumerate(text))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="1,2,3,4,5")
    p.add_argument("--count", type=int, default=8)
    p.add_argument("--urban", action="store_true", help="also urban-ring seed 1 with its real outages")
    args = p.parse_args()
    seeds = [int(s) for s in args.seeds.split(",") if s]
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; suburban, {args.count} "
          "outages of 45 s per seed; mean over the outages (m)\n")
    head = ("KF-NHC RMS", "KF-NHC-ODO RMS", "floor KF-NHC", "floor KF-NHC-ODO", "ODO / floor",
            "KF-NHC growth", "KF-NHC-ODO growth", "k error %")
    print("| seed | " + " | ".join(head) + " |")
    print("|" + "---|" * (len(head) + 1))
    rows = []
    w0 = time.perf_counter()
    for seed in seeds:
        rows.append(row(scores(drive("suburban", seed=seed), METHODS, args.count),
                        scores(drive("suburban", seed=seed, imu_model=PERFECT), METHODS, args.count)))
        print(f"| {seed} | {cells(rows[-1])} |", flush=True)
    print(f"| **mean** | {cells(np.mean(np.array(rows), axis=0), bold=True)} |")
    if args.urban:
        real = scores(drive("urban-ring", seed=1), METHODS, args.count, real=True)
        floor = scores(drive("urban-ring", seed=1, imu_model=PERFECT), METHODS, args.count, real=True)
        print(f"\nurban-ring, seed 1, its {real['kf-nhc']['outages']} own outages stretched to 45 s (m)\n")
        print("| " + " | ".join(head) + " |")
        print("|" + "---|" * len(head))
        print(f"| {cells(row(real, floor))} |")
    print(f"\n{time.perf_counter() - w0:.0f} s")


if __name__ == "__main__":
    main()
