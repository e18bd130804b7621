"""The paper's tables 1-3 for our methods: max and RMS horizontal error in 45 s GPS outages.

    python benchmarks/hybrid_tables.py [--seed 1] [--count 8] [--real] [--unguarded] [--frame enu|window]
        [--seeds 1,2,...] [--methods kf,ukf,...]

Simulated: the suburban scenario (the paper's test 1: 25 min, 23 km) with the IMU-440, Superstar II and
KVH C100 models of unit ``--seed``, ``--count`` outages of 45 s placed by ``fusion.outages.auto_outages``
(each after 95 s of GPS: two KF2 windows to learn from), every method through ``fusion.outages.evaluate``.
``--unguarded``: the hybrid methods always predict, as the paper's do (by default a hybrid falls back
to the plain KF2 correction when its learner does not beat that on held-out windows:
``fusion.hybrid.select``). ``--frame enu``: delta P_E learned in east, north, up, as the paper does
(default: the window's axes, ``fusion.hybrid.to_window``).
``--seeds 1,2,...``: instead, only each method's mean RMS on suburban for each seed (each a different
unit of the same sensor models) and over the seeds, to see how much one drive's table says.
``--real``: also rtklibexplorer's drive 0708 (its real MEMS IMU, synthesised GPS and compass around its
RTK track; ``firmware_sim.importers.rtklibexplorer``), where the data folder is present.

Prints the table in the paper's layout (``tools.cli.tables.outage_table``), then each method's mean RMS as a
fraction of the KF's (the paper: EITF-LSSVM-NARX/KF 8.5 m of the KF's 37.0 m on test 1, 0.23), and the
wall time of each method's run.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

from firmware_sim.streams import Drive, drive
from fusion import hybrid, navigator, outages
from fusion import methods as registry
from tools.cli.tables import outage_table as table

# the paper's methods, the issue's eitf-lssvm-narx-kf-nhc, and the constraints without the EITF beside it
HYBRIDS = [m.name for m in registry.composed() if not m.plain]  # the hybrid builds these
PAPER_METHODS = ("kf", "ukf", "rbf-kf", "lssvm-narx-kf", "wavelet-lssvm-narx-kf", "eitf-lssvm-narx-kf",
                 "eitf-lssvm-narx-kf-nhc", "lssvm-narx-kf-nhc")
# BSD-3 data, kept in the repository with its licence
REAL = Path(__file__).resolve().parents[1] / "tests" / "data" / "rtklibexplorer-drive0708"


def frames_of(d: Drive) -> list:
    return list(navigator.frames_from_arrays(d.imu.to_array(), d.gps.to_array(), d.compass.to_array()))


def evaluate(name: str, d: Drive, methods: list[str], count: int, quiet: bool = False) -> dict[str, float]:
    """The table of drive ``d`` (printed unless ``quiet``); returns each method's mean RMS (m)."""
    frames = frames_of(d)
    config = navigator.NavConfig(declination=math.radians(d.metadata.get("declination_deg", 0.0)))
    t0 = frames[0].t
    duration = frames[-1].t - t0
    starts = outages.auto_outages(duration, outages.gps_fix_times(frames) - t0, 45.0, count)
    results, seconds = [], {}
    for m in methods:  # one at a time, to time each
        w = time.perf_counter()
        results.append(outages.evaluate(frames, d.truth, starts, [m], 45.0, config))
        seconds[m] = time.perf_counter() - w
    merged = {"outages": [{**row, "methods": {m: r["outages"][i]["methods"][m] for r, m in
                                              zip(results, methods, strict=True)}}
                          for i, row in enumerate(results[0]["outages"])],
              "mean": {m: r["mean"][m] for r, m in zip(results, methods, strict=True)}}
    means = {m: merged["mean"][m]["rms"] for m in methods}
    if quiet:
        return means
    print(f"\n{name}: {duration:.0f} s, {len(starts)} outages of 45 s (unit m)\n")
    print(table(merged))
    kf = merged["mean"]["kf"]["rms"] if "kf" in merged["mean"] else math.nan
    print(f"\n{'method':<26}{'mean RMS':>10}{'/ KF':>8}{'run s':>8}{'x real time':>13}")
    for m in methods:
        rms = merged["mean"][m]["rms"]
        print(f"{m:<26}{rms:>10.2f}{rms / kf:>8.2f}{seconds[m]:>8.1f}{duration / seconds[m]:>13.0f}")
    return means


def across_seeds(seeds: list[int], methods: list[str], count: int) -> None:
    """Mean RMS per seed (a different unit of the same IMU, GPS and compass models each) and over all."""
    width = max(len(m) for m in methods) + 2
    print(f"\nsuburban, {count} outages of 45 s per seed: mean RMS (m)\n")
    print(f"{'seed':<8}" + "".join(f"{m:>{width}}" for m in methods))
    rows = []
    for seed in seeds:
        rows.append(evaluate(f"suburban, seed {seed}", drive("suburban", seed=seed), methods, count, True))
        print(f"{seed:<8}" + "".join(f"{rows[-1][m]:>{width}.1f}" for m in methods), flush=True)
    mean = {m: sum(r[m] for r in rows) / len(rows) for m in methods}
    print(f"{'mean':<8}" + "".join(f"{mean[m]:>{width}.1f}" for m in methods))
    if "kf" in mean:
        print(f"{'/ KF':<8}" + "".join(f"{mean[m] / mean['kf']:>{width}.2f}" for m in methods))


def method_list(text: str) -> list[str]:
    """Comma-separated method names, each registered with the navigator (else exit with the known ones)."""
    methods = [m for m in text.split(",") if m]
    unknown = [m for m in methods if not registry.known(m)]
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; known: {registry.names()}")
    return methods


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--seeds", help="comma-separated: only the suburban means, per seed and over them")
    p.add_argument("--count", type=int, default=8)
    p.add_argument("--methods", default=",".join(PAPER_METHODS))
    p.add_argument("--real", action="store_true")
    p.add_argument("--frame", choices=hybrid.FRAMES, default=hybrid.HybridConfig().frame,
                   help="the axes the hybrids learn delta P_E in (fusion.hybrid.HybridConfig.frame)")
    p.add_argument("--unguarded", action="store_true",
                   help="the hybrid methods always predict with their best candidate, as the paper does "
                        "(no fall-back to delta P_E = 0 when predicting nothing scores better)")
    args = p.parse_args()
    base = hybrid.HybridConfig(frame=args.frame, **({"guard": None} if args.unguarded else {}))
    if base != hybrid.HybridConfig():
        for name in HYBRIDS:
            registry.register(name, lambda c, n=name: hybrid.method_parts(n, c, base))
    methods = method_list(args.methods)
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; hybrid methods "
          f"{'unguarded' if args.unguarded else 'guarded'}, delta P_E in {args.frame} axes: "
          f"{', '.join(HYBRIDS)}")
    if args.seeds:
        across_seeds([int(x) for x in args.seeds.split(",")], methods, args.count)
        return
    evaluate(f"suburban, seed {args.seed}", drive("suburban", seed=args.seed), methods, args.count)
    if args.real:
        if not REAL.is_dir():
            print(f"\n{REAL} is not here: real drive skipped")
            return
        from firmware_sim.importers import rtklibexplorer

        evaluate("rtklibexplorer drive 0708", rtklibexplorer.load(REAL, seed=args.seed), methods, args.count)


if __name__ == "__main__":
    main()
