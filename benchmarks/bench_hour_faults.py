"""An hour of driving through every serial fault: the bench itself loses nothing.

    python benchmarks/bench_hour_faults.py [--seconds 3600] [--speed 2] [--keep DIR]

``navhil simulate urban-ring --duration S`` makes the drive; ``navhil replay`` plays its serial devices
(``devices``: the wheel-speed bus left out) onto pty slaves with a plan holding every serial fault kind
(each once every ``PERIOD`` s, on the devices it applies to, cycling), at ``--speed``: the KVH C100's 10 Hz
HDM sentences take about 40 % of its 4800 baud line (the IMU-440's S1 packets 34 % of 115200), so 2.5x is
the most the compass line carries, and garbage bursts on it go beyond that (at 2.5x its line fell behind
its schedule); 2x is the default. This script reads every pty master all the while (the consumer), then
checks that:

- what each port carried equals the plan's schedules (the capture with the faults applied, as
  ``tools.bench.run.prepare`` makes them) byte for byte;
- ``RESULT.mcap``'s raw channels hold exactly those bytes, in order;
- every item was sent once (the report's ``sent`` = ``scheduled``), no byte dropped;

and prints the figure: items and bytes per device, lateness p50 / p99 / max, the time it took.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
PERIOD = 120.0  # s between faults
FAULTS = [  # (kind, device, duration s, own keys)
    ("gps-outage", "superstar2", 30.0, {}),
    ("silence", "kvh", 10.0, {}),
    ("corrupt", "imu440", 20.0, {"rate": 0.001}),
    ("garbage", "kvh", 20.0, {"every": 0.5, "length": 32}),
    ("truncate", "imu440", 5.0, {"rate": 0.5}),
    ("delay", "imu440", 20.0, {"latency": 0.004, "jitter": 0.002}),
    ("clock", "kvh", 30.0, {"ppm": 500}),
    ("baud", "superstar2", 10.0, {"baud": 9600}),
    ("silence", "imu440", 5.0, {}),
    ("corrupt", "superstar2", 20.0, {"rate": 0.002}),
    ("truncate", "kvh", 10.0, {}),
    ("clock", "imu440", 1.0, {"step": 0.05}),
]


def plan_text(seconds: float) -> str:
    out = ['description = "every serial fault, over and over"', 'devices = ["imu440", "superstar2", "kvh"]']
    k = 0
    start = 30.0
    while start + 60 < seconds:
        kind, device, duration, keys = FAULTS[k % len(FAULTS)]
        out += ["", "[[faults]]", f'kind = "{kind}"', f'device = "{device}"', f"start = {start:g}",
                f"duration = {duration:g}", f"seed = {k}"]
        out += [f"{key} = {value!r}" for key, value in keys.items()]
        k += 1
        start += PERIOD
    return "\n".join(out) + "\n"


def main() -> int:
    from hil.vserial import PtyPair
    from tools.bench import plan as plans
    from tools.bench import run as bench
    from tools.capture.reader import Capture

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=3600.0)
    ap.add_argument("--speed", type=float, default=2.0)
    ap.add_argument("--keep", type=Path, help="keep the drive, the plan and RESULT.mcap in this folder")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="navhil-hour-") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        capture, plan_path, result = folder / "drive.mcap", folder / "plan.toml", folder / "result.mcap"
        t = time.monotonic()
        if not capture.exists():
            subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "urban-ring", "--duration",
                            str(args.seconds), "-o", str(capture), "--no-progress"], cwd=ROOT, check=True)
        made = time.monotonic() - t
        plan_path.write_text(plan_text(args.seconds))
        plan = plans.load(plan_path)
        expected = bench.prepare(bench.Options(capture, plan=plan, devices=plan.devices)).schedules
        ptys = {d: PtyPair() for d in ("imu440", "superstar2", "kvh")}
        got = {d: bytearray() for d in ptys}
        t = time.monotonic()
        try:
            proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "replay", str(capture), "--plan",
                                     str(plan_path), "--imu", ptys["imu440"].path, "--gps",
                                     ptys["superstar2"].path, "--compass", ptys["kvh"].path, "--speed",
                                     str(args.speed), "--json", "-o", str(result)],
                                    cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
            masters = {p.master: d for d, p in ptys.items()}
            while proc.poll() is None:
                for fd in select.select(list(masters), [], [], 0.1)[0]:
                    got[masters[fd]] += os.read(fd, 65536)
            for fd, d in masters.items():
                while select.select([fd], [], [], 0)[0]:
                    got[d] += os.read(fd, 65536)
            out = proc.stdout.read() if proc.stdout else ""
        finally:
            for p in ptys.values():
                p.close()
        took = time.monotonic() - t
        rep = json.loads(out)
        bad = []
        with Capture(result) as c:
            recorded = {d: b"".join(b for _, b in c.raw(d)) for d in expected}
        for d, schedule in expected.items():
            sent = b"".join(b for _, b in schedule)
            if bytes(got[d]) != sent:
                bad.append(f"{d}: the port carried {len(got[d])} bytes, the plan has {len(sent)}")
            if recorded[d] != sent:
                bad.append(f"{d}: RESULT.mcap holds {len(recorded[d])} bytes, the plan has {len(sent)}")
            s = rep["sent"][d]
            if s["sent"] != s["scheduled"] or s["dropped_bytes"]:
                bad.append(f"{d}: {s['sent']} of {s['scheduled']} sent, {s['dropped_bytes']} bytes dropped")
        print(f"{args.seconds:g} s of urban-ring at {args.speed:g}x, {len(plan.faults)} serial faults "
              f"({len({f.kind for f in plan.faults})} kinds); simulated in {made:.0f} s, replayed and "
              f"checked in {took:.0f} s; exit {proc.returncode}")
        print("| device | items sent / planned | bytes | equal to the plan (port, RESULT.mcap) "
              "| late p50 / p99 / max us |")
        print("|---|---|---|---|---|")
        for d, schedule in expected.items():
            s = rep["sent"][d]
            late = s["late_us"]
            sent = b"".join(b for _, b in schedule)
            same = f"{'yes' if bytes(got[d]) == sent else 'NO'}, {'yes' if recorded[d] == sent else 'NO'}"
            print(f"| {d} | {s['sent']} / {s['scheduled']} | {len(sent)} | {same} | {late['p50']:.0f} / "
                  f"{late['p99']:.0f} / {late['max']:.0f} |")
        for line in bad:
            print("FAILED:", line)
        return 1 if bad or proc.returncode != 0 else 0


if __name__ == "__main__":
    sys.exit(main())
