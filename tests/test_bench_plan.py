"""A plan or an argument ``navhil replay`` cannot run is one line on stderr and exit 2, before any port is
made; the shipped plans parse."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from tools.bench import plan as plans
from tools.capture.simulated import write_capture
from tools.capture.writer import CaptureWriter

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = scenario_from_dict({
    "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
    "segments": [{"kind": "standstill", "duration": 3}]})


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    # the three serial devices only: a simulated drive's vehicle bus would ask for a CAN unit as well
    return write_capture(drive(SCENARIO, seed=1, duration=2.0, odometer=None),
                         tmp_path_factory.mktemp("plan") / "c.mcap")


BAD_PLANS = {
    "unknown key": ('speeed = 2\n', "unknown key 'speeed'"),
    "unknown fault kind": ('[[faults]]\nkind = "lightning"\nstart = 1\nduration = 1\n',
                           "unknown fault kind 'lightning'"),
    "fault key of another kind": ('[[faults]]\nkind = "silence"\ndevice = "kvh"\nstart = 0\nduration = 1\n'
                                  'rate = 0.1\n', "unknown key 'rate'"),
    "device the capture lacks": ('[[faults]]\nkind = "bus-off"\nstart = 0.5\nduration = 1\n',
                                 "on can, which the capture has not"),
    "fault after the capture": ('[[faults]]\nkind = "silence"\ndevice = "imu440"\nstart = 30\nduration = 1\n',
                                "after the capture's end"),
    "fault device it cannot have": ('[[faults]]\nkind = "gps-outage"\ndevice = "kvh"\nstart = 0\n'
                                    'duration = 1\n', "cannot have this fault"),
    "unknown message": ('[[checks]]\nmessage = "XYZ"\n', "unknown message 'XYZ'"),
    "latency without a stimulus": ('[[checks]]\nmessage = "ARI"\nlatency_p99_ms = 5\n', "needs after"),
    "wrong type": ('[[faults]]\nkind = "corrupt"\ndevice = "imu440"\nstart = 0\nduration = "long"\n',
                   "duration must be"),
    "not TOML": ('[[faults]\n', "is not valid TOML"),
    "unknown device to play": ('devices = ["gps"]\n', "unknown device 'gps' in devices"),
    "fault on a device not played": ('devices = ["imu440"]\n[[faults]]\nkind = "silence"\ndevice = "kvh"\n'
                                     'start = 0\nduration = 1\n', "not among the devices played"),
}


def navhil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", "replay", *args], cwd=ROOT, text=True,
                          capture_output=True, timeout=60)


@pytest.mark.parametrize("case", sorted(BAD_PLANS))
def test_a_bad_plan_is_one_line_and_exit_2(case: str, capture: Path, tmp_path: Path) -> None:
    text, expected = BAD_PLANS[case]
    plan = tmp_path / "plan.toml"
    plan.write_text(text)
    r = navhil(str(capture), "--ports-dir", str(tmp_path / "ports"), "--plan", str(plan))
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("navhil replay: "), r.stderr
    assert expected in r.stderr, r.stderr
    assert not (tmp_path / "ports").exists() or not any((tmp_path / "ports").iterdir())


def test_bad_arguments_are_one_line_and_exit_2(capture: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    with CaptureWriter(empty, {"devices": {}}) as w:
        w.log(0.0, "info", "nothing else")
    a_file = tmp_path / "file"
    a_file.write_text("x")
    cases = [
        ([str(empty), "--ports-dir", str(tmp_path / "p")], "has no raw channel"),
        ([str(capture), "--ports-dir", str(tmp_path / "p"), "--from", "50"], "after the capture's end"),
        ([str(capture), "--ports-dir", str(tmp_path / "p"), "--from", "1", "--to", "0.5"], "after --from"),
        ([str(capture)], "no ports"),
        ([str(tmp_path / "missing.mcap"), "--ports-dir", str(tmp_path / "p")], "no such file"),
        ([str(capture), "--ports-dir", str(a_file / "sub")], "--ports-dir"),
        ([str(capture), "--ports-dir", str(tmp_path / "p"), "-o", str(tmp_path)], "is a directory"),
        ([str(capture), "--ports-dir", str(tmp_path / "p"), "--imu", "/dev/null"], "not both"),
        ([str(capture), "--imu", "/nonexistent/tty"], "no port for"),
        ([str(capture), "--imu", "/nonexistent/tty", "--gps", "/nonexistent/a",
          "--compass", "/nonexistent/b"], "cannot open the ports"),
        ([str(capture), "--ports-dir", str(tmp_path / "p"), "--devices", "kvh,kvh"], "named twice"),
        ([str(capture), "--ports-dir", str(tmp_path / "p"), "--devices", "imu440,can"], "has no can to play"),
    ]
    for args, expected in cases:
        r = navhil(*args)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and expected in r.stderr, (args, r.stderr)


@pytest.mark.parametrize("name", ["gateway-j1939.toml", "gateway-j1939-fused.toml", "foreign-unit.toml",
                                  "hil-test.toml"])
def test_the_shipped_plans_parse(name: str) -> None:
    p = plans.load(ROOT / "docs" / "plans" / name)
    assert p.checks and p.description
