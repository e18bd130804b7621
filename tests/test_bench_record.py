"""The bench itself loses nothing: with every serial fault of a plan at once, what ``navhil replay`` wrote
to the ports equals, byte for byte, the plan's schedules (the capture with its faults applied), and
RESULT.mcap's raw channels hold exactly those bytes, in order."""

from __future__ import annotations

from pathlib import Path

from hil.vserial import PtyPair
from tests.benchkit import drain, replay, scenario, serial_capture
from tools.bench import plan as plans
from tools.bench import run as bench
from tools.capture.reader import Capture

SCENARIO = scenario(1, 6.0, 5)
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
    capture = serial_capture(tmp_path / "c.mcap", SCENARIO, 5, 4.0)
    plan_path = tmp_path / "plan.toml"
    plan_path.write_text(PLAN)
    plan = plans.load(plan_path)
    expected = bench.prepare(bench.Options(capture, plan=plan)).schedules
    assert len(plan.faults) == 8
    ptys = {d: PtyPair() for d in ("imu440", "superstar2", "kvh")}
    try:
        proc = replay([str(capture), "--plan", str(plan_path), "--imu", ptys["imu440"].path,
                       "--gps", ptys["superstar2"].path, "--compass", ptys["kvh"].path,
                       "-o", str(tmp_path / "r.mcap")])
        got = drain(proc, {d: p.master for d, p in ptys.items()})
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


def test_a_line_behind_its_schedule_is_sent_to_its_end(tmp_path: Path) -> None:
    """Garbage bursts that need more than the compass's 4800 baud line carries: the line falls behind its
    schedule and goes on sending after the schedule's end; the run waits for it, so every item goes out
    whole (a run that stopped at the schedule's end cut the last second's sentences, one of them half)."""
    import json

    capture = serial_capture(tmp_path / "c.mcap", SCENARIO, 5, 3.0)
    plan_path = tmp_path / "plan.toml"
    # 0.6 s of 56-byte bursts every 50 ms near the end: about a second's backlog on the line when the
    # schedule ends, while the whole still fits the line (the replay refuses a window that does not)
    plan_path.write_text('devices = ["kvh"]\n[[faults]]\nkind = "garbage"\ndevice = "kvh"\nstart = 2.2\n'
                         'duration = 0.6\nevery = 0.05\nlength = 56\nseed = 1\n')
    plan = plans.load(plan_path)
    expected = b"".join(b for _, b in bench.prepare(bench.Options(capture, plan=plan,
                                                                  devices=plan.devices)).schedules["kvh"])
    assert len(expected) > 19 * 30 + 500  # the sentences and the bursts
    with PtyPair() as pty:
        proc = replay([str(capture), "--plan", str(plan_path), "--compass", pty.path, "--json"])
        got = drain(proc, {"kvh": pty.master})
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, out + err
    sent = json.loads(out)["sent"]["kvh"]
    assert sent["sent"] == sent["scheduled"] and got["kvh"] == expected
