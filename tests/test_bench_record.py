"""The bench itself loses nothing: with every serial fault of a plan at once, what ``navhil replay`` wrote
to the ports equals, byte for byte, the plan's schedules (the capture with its faults applied), and
RESULT.mcap's raw channels hold exactly those bytes, in order."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from hil.vserial import PtyPair
from tools.bench import plan as plans
from tools.bench import run as bench
from tools.capture.reader import Capture
from tools.capture.simulated import write_capture

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = scenario_from_dict({
    "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
    "segments": [{"kind": "standstill", "duration": 1}, {"kind": "accelerate", "speed": 6.0},
                 {"kind": "cruise", "duration": 5}]})
PLAN = """
[[faults]]
kind = "gps-outage"
start = 0.5
duration = 2

[[faults]]
kind = "silence"
device = "kvh"
start = 0.2
duration = 0.5

[[faults]]
kind = "corrupt"
device = "imu440"
start = 0.5
duration = 1
rate = 0.01
seed = 1

[[faults]]
kind = "garbage"
device = "kvh"
start = 1
duration = 1
every = 0.3
seed = 2

[[faults]]
kind = "truncate"
device = "imu440"
start = 1.6
duration = 0.3
seed = 3

[[faults]]
kind = "delay"
device = "imu440"
start = 2
duration = 0.5
latency = 0.004
jitter = 0.002
seed = 4

[[faults]]
kind = "clock"
device = "kvh"
start = 2
duration = 1
ppm = 500

[[faults]]
kind = "baud"
device = "superstar2"
start = 2.5
duration = 1
baud = 9600
"""


def test_what_was_sent_is_the_plan_byte_for_byte(tmp_path: Path) -> None:
    capture = write_capture(drive(SCENARIO, seed=5, duration=4.0, odometer=None), tmp_path / "c.mcap")
    plan_path = tmp_path / "plan.toml"
    plan_path.write_text(PLAN)
    plan = plans.load(plan_path)
    expected = bench.prepare(bench.Options(capture, plan=plan)).schedules
    assert len(plan.faults) == 8
    ptys = {d: PtyPair() for d in ("imu440", "superstar2", "kvh")}
    try:
        proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "replay", str(capture), "--plan",
                                 str(plan_path), "--imu", ptys["imu440"].path,
                                 "--gps", ptys["superstar2"].path, "--compass", ptys["kvh"].path,
                                 "-o", str(tmp_path / "r.mcap")],
                                cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        got = {d: b"" for d in ptys}
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            ready, _, _ = select.select([p.master for p in ptys.values()], [], [], 0.1)
            for d, p in ptys.items():
                if p.master in ready:
                    got[d] += os.read(p.master, 4096)
        out, err = proc.communicate(timeout=30)
    finally:
        for p in ptys.values():
            p.close()
    assert proc.returncode == 0, out + err
    with Capture(tmp_path / "r.mcap") as c:
        for d, schedule in expected.items():
            sent = b"".join(b for _, b in schedule)
            assert got[d] == sent, d  # what the port carried
            assert b"".join(b for _, b in c.raw(d)) == sent, d  # what the record says went
    with Capture(capture) as c:
        original = {d: b"".join(b for _, b in c.raw(d)) for d in expected}
    assert all(original[d] != b"".join(b for _, b in expected[d]) for d in expected)  # the faults did act
