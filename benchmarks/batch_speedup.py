"""navhil batch --run convert on a local Dask cluster with 2 workers against 1, and against a plain loop in
this process over the same per-file work (convert, then the summary of the capture written), side by side.

    python benchmarks/batch_speedup.py [--files 8] [--minutes 5] [--kind imu-dump]
    python benchmarks/batch_speedup.py --kind capture --files 50 --minutes 60 --distinct 2 --no-loop

Inputs, ``--files`` of them, ``--minutes`` each:

- ``imu-dump``: raw IMU-440 dumps of firmware_sim drives;
- ``capture``: captures of the whole rig (IMU-440, Superstar II, KVH and the wheel-speed bus) written by
  ``navhil simulate``, which ``convert`` decodes again from their raw channels: what a fleet's logging
  units bring back.

``--distinct K`` simulates K drives (different seeds) and copies them round until there are ``--files``
(default: every file its own drive); the work per file does not depend on the seed, and an hour of the
rig takes a while to simulate. Each run's wall time includes starting and stopping its cluster; the
start-up alone is measured too, so the speed-up of the work itself can be read off. On a machine whose
cores are shared the speed-up is bounded by the cores actually free. ``--no-loop`` skips the plain loop,
which takes as long as the one-worker run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from firmware_sim.streams import drive
from tools.capture.batch import batch, client, run_one


def make_inputs(d: Path, kind: str, files: int, minutes: float, distinct: int) -> list[Path]:
    """``files`` inputs in ``d``: ``distinct`` drives (seeds 0..), then copies of them round."""
    made: list[Path] = []
    for seed in range(distinct or files):
        if kind == "imu-dump":
            writes = drive("urban-ring", seed=seed, duration=minutes * 60.0).streams["imu440"]
            path = d / f"imu-{seed}.bin"
            path.write_bytes(b"".join(data for _, data in writes))
        else:
            path = d / f"rig-{seed}.mcap"
            subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "urban-ring", "--seed", str(seed),
                            "--duration", str(minutes * 60.0), "-o", str(path), "--no-progress"],
                           check=True, stderr=subprocess.DEVNULL)
        made.append(path)
    out = list(made)
    while len(out) < files:
        src = made[len(out) % len(made)]
        path = d / f"{src.stem}-copy{len(out)}{src.suffix}"
        shutil.copyfile(src, path)
        out.append(path)
    return out[:files]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", type=int, default=8)
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--kind", choices=("imu-dump", "capture"), default="imu-dump")
    ap.add_argument("--distinct", type=int, default=0, help="drives to simulate (default: one a file)")
    ap.add_argument("--no-loop", action="store_true", help="skip the plain loop in this process")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        start = time.perf_counter()
        files = make_inputs(d, args.kind, args.files, args.minutes, args.distinct)
        size = sum(p.stat().st_size for p in files) / 1e6
        print(f"{len(files)} {args.kind}s of {args.minutes:g} min ({size:.1f} MB, "
              f"{args.distinct or len(files)} distinct, made in {time.perf_counter() - start:.0f} s), "
              f"cores: {os.cpu_count()}")
        serial = None
        if not args.no_loop:
            each = []
            for p in files:  # the same per-file work (convert, then the summary of what it wrote), no Dask
                start = time.perf_counter()
                run_one("convert", str(p), {"out_dir": str(d / "serial")})
                each.append(time.perf_counter() - start)
            serial = sum(each)
            print(f"plain loop in this process: {serial:.1f} s "
                  f"(median {statistics.median(each):.2f} s a file)")
        walls, work = {}, {}
        for workers in (1, 2):
            start = time.perf_counter()
            c, cluster = client(None, workers, 5.0)
            c.close()
            cluster.close()
            startup = time.perf_counter() - start
            start = time.perf_counter()
            rows = batch(files, "convert", {"out_dir": str(d / f"w{workers}")}, workers=workers)
            walls[workers] = time.perf_counter() - start
            work[workers] = walls[workers] - startup
            assert all(r["ok"] for r in rows), [r["error"] for r in rows if not r["ok"]]
            pids = len({r["worker_pid"] for r in rows})
            shutil.rmtree(d / f"w{workers}")  # an hour's capture is some 50 MB: keep one run's on disk
            print(f"batch, {workers} worker(s): {walls[workers]:.1f} s wall (cluster start + stop alone "
                  f"{startup:.1f} s; work {work[workers]:.1f} s; median "
                  f"{statistics.median(r['seconds'] for r in rows):.2f} s a file), {pids} worker process(es)")
        print(f"speed-up 2 workers / 1: {walls[1] / walls[2]:.2f} wall, {work[1] / work[2]:.2f} work"
              + (f"; plain loop / 2 workers: {serial / walls[2]:.2f} wall" if serial else ""))
        hours = len(files) * args.minutes / 60.0
        print(f"2 workers: {hours:g} h of input in {walls[2]:.0f} s, "
              f"{hours * 3600 / walls[2]:.0f}x real time")
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        print(f"load average at the end: {load} (other processes share the cores)")


if __name__ == "__main__":
    main()
