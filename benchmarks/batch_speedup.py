"""navhil batch --run convert on a local Dask cluster with 2 workers against 1, and against a plain loop in
this process over the same per-file work (convert, then the summary of the capture written), side by side.

    python benchmarks/batch_speedup.py [--files 8] [--minutes 5]

Inputs: ``--files`` raw IMU-440 dumps (firmware_sim drives, ``--minutes`` each, different seeds). Each
run's wall time includes starting and stopping its cluster; the start-up alone is measured too, so the
speed-up of the work itself can be read off. On a machine whose cores are shared the speed-up is bounded
by the cores actually free.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from firmware_sim.streams import drive
from tools.capture.batch import batch, client, run_one


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", type=int, default=8)
    ap.add_argument("--minutes", type=float, default=5.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        files = []
        for seed in range(args.files):
            writes = drive("urban-ring", seed=seed, duration=args.minutes * 60.0).streams["imu440"]
            path = d / f"imu-{seed}.bin"
            path.write_bytes(b"".join(data for _, data in writes))
            files.append(path)
        size = sum(p.stat().st_size for p in files) / 1e6
        print(f"{len(files)} IMU-440 dumps of {args.minutes:g} min ({size:.1f} MB), cores: {os.cpu_count()}")
        each = []
        for p in files:  # the same per-file work (convert, then the summary of what it wrote), no Dask
            start = time.perf_counter()
            run_one("convert", str(p), {"out_dir": str(d / "serial")})
            each.append(time.perf_counter() - start)
        serial = sum(each)
        print(f"plain loop in this process: {serial:.1f} s (median {statistics.median(each):.2f} s a file)")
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
            print(f"batch, {workers} worker(s): {walls[workers]:.1f} s wall (cluster start + stop alone "
                  f"{startup:.1f} s; work {work[workers]:.1f} s; median "
                  f"{statistics.median(r['seconds'] for r in rows):.2f} s a file), {pids} worker process(es)")
        print(f"speed-up 2 workers / 1: {walls[1] / walls[2]:.2f} wall, {work[1] / work[2]:.2f} work; "
              f"plain loop / 2 workers: {serial / walls[2]:.2f} wall")
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        print(f"load average at the end: {load} (other processes share the cores)")


if __name__ == "__main__":
    main()
