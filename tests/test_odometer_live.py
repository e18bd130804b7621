"""``navhil simulate --live --can``: the vehicle's CAN bus beside the three devices, an slcan adapter end at
``DIR/can`` carrying the wheel speed, which ``navhil log --can`` records on ``/can/raw`` as it would on the
vehicle; the link goes when the command ends."""

from __future__ import annotations

import itertools
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from drivers.frames import MessageFrame
from tools.capture.reader import Capture

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = """
name = "short"
start = {lat = 31.9, lon = 118.8, height = 15.0, heading = 45.0, utc = "2019-05-14T09:00:00Z"}
segments = [{kind = "standstill", duration = 2}, {kind = "accelerate", speed = 10.0},
            {kind = "cruise", duration = 60}]
"""
CAN_LINE = re.compile(r"^\s+can\s+(\S+)\s+\(slcan, 250000 bit/s, (\S+)\)$")


def test_the_logger_records_the_simulated_wheel_speed_from_the_slcan_bus(tmp_path: Path) -> None:
    scenario = tmp_path / "short.toml"
    scenario.write_text(SCENARIO)
    folder = tmp_path / "ports"
    sim = subprocess.Popen([sys.executable, "-m", "tools.cli", "simulate", str(scenario), "--live", "--can",
                            "--ports-dir", str(folder)], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE)
    log = None
    try:
        assert sim.stdout is not None
        hint, can_path = None, None
        for line in sim.stdout:
            if m := CAN_LINE.match(line.rstrip("\n")):
                can_path = Path(m[1])
                assert can_path == folder / "can" and str(can_path.resolve()) == m[2]
            if line.startswith("log it with: navhil log "):
                hint = line.rstrip("\n")
                break
        assert hint is not None and can_path is not None
        assert f"--can slcan:{can_path}@250000" in hint
        out = tmp_path / "drive.mcap"
        args = hint.removeprefix("log it with: navhil log ").split()
        args[args.index("-o") + 1] = str(out)
        log = subprocess.Popen([sys.executable, "-m", "tools.cli", "log", *args, "--method", "none",
                                "--quiet", "--duration", "6"], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE)
        _, err = log.communicate(timeout=120)
        assert log.returncode == 0, err
        with Capture(out) as c:
            speeds = [f for f in c.frames(["can"]) if type(f) is MessageFrame and f.kind == "CCVS1"]
            assert c.decoder_stats("can")["unknown_messages"] == 0
        assert len(speeds) >= 30  # 10 Hz over most of the 6 s
        values = [f.fields["wheel_speed"] for f in speeds]
        assert all(0.0 <= v < 12.0 for v in values) and max(values) > 1.0  # the car drives off
        assert all(b.t > a.t for a, b in itertools.pairwise(speeds))
    finally:
        if log is not None and log.poll() is None:
            log.kill()
        sim.send_signal(signal.SIGINT)
        try:
            rest, err = sim.communicate(timeout=30)
        finally:
            sim.kill()
    assert sim.returncode == 0, err
    assert "simulate: stopped" in rest and "Traceback" not in err
    deadline = time.monotonic() + 5
    while list(folder.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(folder.iterdir()) == []
