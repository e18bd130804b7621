"""The gateway's J1939 latency on the HIL bench, against a bare unit run side by side.

    python benchmarks/gateway_latency.py [--seconds 60] [--load]

One simulated suburban capture (from 50 s in, after the receiver's first fix), replayed by ``navhil
replay`` at 1x onto ptys, three times with a different unit on the ports:

- ``navhil log --method none --can-out``: navhil's gateway, each IMU-440 sample as ARI + ACCS;
- ``navhil log --method kf --can-out``: the same with live fusion, so VP1 goes out too (20 Hz solutions:
  the latency from a fix is to the first VP1 after it, which fusion computed from what came before);
- the baseline, ``tests/foreign_unit.py``: a bare loop that finds S1 packets and #20 fixes with a few
  lines of its own and writes ARI / VP1 at once: what a reader with no logger behind it costs.

Latency = the unit's frame on the bus (when the bench's slcan end read it) minus the first byte of the
stimulus on the wire (its actual send time), ms: p50 / p99 / max, with frames lost (stimuli without an
output within a second). ``--load`` runs a process spinning a core beside each run (the 2-core machine
busy with other work). Figures: the issue's targets are ARI p99 <= 2 ms and VP1 p99 <= 20 ms, 0 lost;
the ARI latency here includes the S1 packet's own line time at 115200 baud (about 3.4 ms for 39 bytes),
which no unit can beat, since it cannot act on a sample before its last byte.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
START = 50.0  # s into the drive: after the Superstar II's time to first fix (45 s)

PLAN = """
description = "benchmark"
open_timeout = 180
devices = ["imu440", "superstar2", "kvh"]  # the units here read no vehicle bus
{unit}
[[checks]]
name = "ARI"
message = "ARI"
after = "imu440"

[[checks]]
name = "VP1"
message = "VP1"
after = "fix"
"""
LOGGER_UNIT = """
[unit]
command = ["{{python}}", "-m", "tools.cli", "log", "--imu", "{{ports}}/imu440",
           "--gps", "{{ports}}/superstar2", "--compass", "{{ports}}/kvh",
           "--can-out", "slcan:{{ports}}/out-can@500000", "--method", "{method}",
           "--quiet", "-o", "{{workdir}}/unit.mcap"]
ready = "{{workdir}}/unit.mcap.part"
"""
FOREIGN_UNIT = """
[unit]
command = ["{python}", "tests/foreign_unit.py", "{ports}"]
"""


def _spin(stop: mp.synchronize.Event) -> None:
    while not stop.is_set():
        pass


def run(capture: Path, unit: str, seconds: float, folder: Path, load: bool) -> dict:
    plan = folder / "plan.toml"
    plan.write_text(PLAN.format(unit=unit))
    stop = mp.get_context("fork").Event()
    hog = mp.get_context("fork").Process(target=_spin, args=(stop,), daemon=True) if load else None
    if hog is not None:
        hog.start()
    try:
        r = subprocess.run([sys.executable, "-m", "tools.cli", "replay", str(capture), "--ports-dir",
                            str(folder / "ports"), "--plan", str(plan), "--from", str(START), "--to",
                            str(START + seconds), "--json"], cwd=ROOT, capture_output=True, text=True,
                           timeout=seconds + 600)
    finally:
        stop.set()
        if hog is not None:
            hog.join(5)
    if not r.stdout.strip():
        raise SystemExit(f"replay failed: {r.stderr.strip().splitlines()[-1:]}")
    return json.loads(r.stdout)


def _cell(c: dict) -> str:
    lat = c.get("latency_ms") or {}
    if not c.get("matched"):
        return "-"
    return (f"{lat['p50']:.2f} / {lat['p99']:.2f} / {lat['max']:.2f}  lost {c['lost']}/{c['stimuli']}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--load", action="store_true", help="a process spinning a core beside each run")
    ap.add_argument("--units", default="none,kf,bare",
                    help="comma-separated units to run: none, kf (navhil log --method none / kf), bare")
    args = ap.parse_args()
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="navhil-bench-") as tmp:
        folder = Path(tmp)
        capture = folder / "drive.mcap"
        subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "suburban", "--seed", "1",
                        "--duration", str(START + args.seconds + 1), "-o", str(capture), "--no-progress"],
                       cwd=ROOT, check=True, capture_output=True)
        rows = []
        units = {"none": ("navhil log --method none", LOGGER_UNIT.format(method="none")),
                 "kf": ("navhil log --method kf", LOGGER_UNIT.format(method="kf")),
                 "bare": ("bare unit (tests/foreign_unit.py)", FOREIGN_UNIT)}
        for name, unit in (units[u] for u in args.units.split(",")):
            sub = folder / name.split()[0] / str(len(rows))
            sub.mkdir(parents=True)
            t = time.monotonic()
            rep = run(capture, unit, args.seconds, sub, args.load)
            checks = {c["name"]: c for c in rep["checks"]}
            late = rep["sent"]["imu440"]["late_us"]
            if late.get("p99") is None:
                raise SystemExit(f"{name}: the bench sent nothing it could time: {json.dumps(rep)[:3000]}")
            rows.append((name, _cell(checks["ARI"]), _cell(checks["VP1"]), f"{late['p99']:.0f}",
                         f"{time.monotonic() - t:.0f}"))
    loaded = ", a core loaded" if args.load else ""
    print(f"J1939 latency on the bench, {args.seconds:g} s of suburban at 1x{loaded} "
          f"(load average {load:.2f} before, {os.getloadavg()[0]:.2f} after)")
    print("| unit | IMU sample -> ARI ms p50 / p99 / max | fix -> VP1 ms p50 / p99 / max | bench late p99 us "
          "(IMU) | run s |")
    print("|---|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
