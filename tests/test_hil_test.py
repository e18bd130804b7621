"""``navhil hil-test``: a simulated capture replayed over ptys into the real logger (both real processes)
comes back whole and on time; a replay that damages packets on the way is caught packet by packet, and
one that sends no frame at all fails. Stopped by SIGTERM or SIGKILL, hil-test leaves no process behind.
Timing is asserted only with a wide margin (the machine is shared)."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from drivers import j1939
from drivers.frames import ImuFrame
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from hil import timing
from tools.bench import logger_unit as hil_test_cmd
from tools.capture.simulated import write_capture
from tools.capture.writer import CaptureWriter
from tools.cli import main

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = scenario_from_dict({
    "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
    "segments": [{"kind": "standstill", "duration": 2}, {"kind": "accelerate", "speed": 8.0},
                 {"kind": "cruise", "duration": 10}]})
SECONDS = 6.0
MARGIN_US = 250_000  # p99 of the arrival error: catches a wrong clock or a stuck reader, not a busy machine


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    d = drive(SCENARIO, seed=3, duration=SECONDS)
    return write_capture(d, tmp_path_factory.mktemp("hil") / "short.mcap")


def test_replay_through_the_logger_loses_nothing(capture: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "tools.cli", "hil-test", str(capture), "--json"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads(r.stdout)
    plan, bauds = hil_test_cmd.schedules(capture)
    # the simulated drive carries the vehicle's wheel speed on CAN beside the three serial devices
    expected = {d: len(timing.decode(d, s, bauds[d])) for d, s in plan.items() if d != "can"}
    assert expected["imu440"] == 601 and expected["kvh"] == 61 and expected["superstar2"] >= 6
    assert set(report) == {"devices"} and set(report["devices"]) == {*expected, "can"}
    assert report["devices"]["can"]["sent"] == report["devices"]["can"]["received"] == len(plan["can"]) > 0
    for device, got in report["devices"].items():
        assert got["sent"] == got["received"] == expected.get(device, len(plan[device])), device
        assert (got["lost"], got["duplicated"], got["altered"]) == (0, 0, 0), device
        e = got["error_us"]
        assert 0 <= e["p50"] <= e["p99"] <= e["max"] and e["p99"] < MARGIN_US, (device, e)


def test_can_frames_are_replayed_onto_the_loggers_slcan_bus(tmp_path: Path) -> None:
    """A capture with a CAN channel: its frames go onto an slcan hub the logger records with --can."""
    d = drive(SCENARIO, seed=3, duration=3.0)
    samples = [ImuFrame("j1939:0x90", "ARI+ACCS", None, (0.1, 0.2 + 0.01 * k, 9.7), (0.01, 0.0, -0.02 * k))
               for k in range(100)]
    path = tmp_path / "can.mcap"
    meta = {"devices": {"imu440": d.devices["imu440"], "can": {"bus": "slcan:/dev/ttyACM0@250000"}}}
    with CaptureWriter(path, meta) as w:
        for t, data in d.streams["imu440"]:
            w.raw("imu440", t, data)
        for k, f in enumerate(samples):  # an ARI + ACCS pair every 20 ms, back to back
            for n, m in enumerate(j1939.imu_messages(f, source=0x90)):
                w.can(0.02 * k + 0.0006 * n, m)
    r = subprocess.run([sys.executable, "-m", "tools.cli", "hil-test", str(path), "--json"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads(r.stdout)["devices"]
    assert report["can"]["sent"] == report["can"]["received"] == 200
    assert report["imu440"]["sent"] == report["imu440"]["received"] == len(d.streams["imu440"])
    for got in report.values():
        assert (got["lost"], got["duplicated"], got["altered"]) == (0, 0, 0), got
        assert got["error_us"]["p99"] < MARGIN_US, got


def _drop_middle_byte(schedule: list[tuple[float, bytes]], every: int) -> tuple[list, set[int]]:
    hit = set(range(every // 2, len(schedule), every))
    return [(t, b[:len(b) // 2] + b[len(b) // 2 + 1:] if k in hit else b)
            for k, (t, b) in enumerate(schedule)], hit


def test_bytes_dropped_on_the_way_are_counted_lost(capture: Path, tmp_path: Path) -> None:
    """The replay sends packets with a byte missing; compared with what should have been sent (the
    intact payloads at the times the replay sent them), each damaged packet is one lost frame."""
    plan, bauds = hil_test_cmd.schedules(capture, duration=3.0)
    damaged, hits = {}, {}
    for device, every in (("imu440", 25), ("kvh", 7)):
        damaged[device], hits[device] = _drop_middle_byte(plan[device], every)
    damaged["superstar2"] = plan["superstar2"]
    result, got, _ = hil_test_cmd.replay_into_logger(damaged, bauds, 1.0, tmp_path)
    sent = result.played
    intended = {d: [(float(t), plan[d][i][1]) for t, i in zip(sent[d].planned, sent[d].index, strict=True)]
                for d in damaged}
    report = timing.compare(intended, got, bauds)
    assert hil_test_cmd.failed(report)
    for device, d in report["devices"].items():
        n_hit = len(hits.get(device, ()))
        assert (d["lost"], d["duplicated"], d["altered"]) == (n_hit, 0, 0), (device, d)
        assert d["received"] == d["sent"] - n_hit
    assert len(hits["imu440"]) == 12 and len(hits["kvh"]) == 4
    # and against what was really sent, the logger's record is whole
    assert not hil_test_cmd.failed(hil_test_cmd.compare(result, got, bauds))


def test_bad_input_is_one_line(tmp_path: Path, capture: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["hil-test", str(tmp_path / "none.mcap")]) == 2
    assert main(["hil-test", str(capture), "--speed", "3"]) == 2  # the IMU's line could, not the compass's
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and "cannot read" in err[0] and "kvh needs" in err[1] and "4800 baud" in err[1]


def test_a_channel_of_noise_sends_no_frame_and_fails(tmp_path: Path) -> None:
    """Random bytes on the IMU's raw channel: replayed and recorded whole, but no frame was tested, so
    the run fails (exit 1), in the JSON (the device's problems) and in the table."""
    rng = random.Random(11)
    path = tmp_path / "noise.mcap"
    with CaptureWriter(path, {"devices": {"imu440": {"baud": 115200}}}) as w:
        for k in range(100):
            w.raw("imu440", 0.02 * k, rng.randbytes(30))
    plan, bauds = hil_test_cmd.schedules(path)
    assert timing.decode("imu440", plan["imu440"], bauds["imu440"]) == []  # noise indeed
    r = subprocess.run([sys.executable, "-m", "tools.cli", "hil-test", str(path), "--json"],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    got = json.loads(r.stdout)["devices"]["imu440"]
    assert got["sent"] == got["received"] == 0
    assert got["problems"] == [hil_test_cmd.NO_FRAMES]
    r = subprocess.run([sys.executable, "-m", "tools.cli", "hil-test", str(path)],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    row = next(ln for ln in lines if ln.startswith("imu440"))
    assert row.endswith(f"FAILED: {hil_test_cmd.NO_FRAMES}")
    assert lines[-1] == f"hil-test: FAILED: imu440: {hil_test_cmd.NO_FRAMES}"


def _children_once_replaying(proc: subprocess.Popen, tmp: Path) -> list[psutil.Process]:
    """hil-test's processes (the logger, the replay) once the replay runs: the logger is recording in
    the temporary folder under ``tmp`` and a second child (the replay) has started."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        children = psutil.Process(proc.pid).children(recursive=True)
        if len(children) >= 2 and list(tmp.glob("navhil-hil-*/replayed.mcap.part")):
            return children
        time.sleep(0.02)
    raise AssertionError("the replay did not start")


def _still_running(procs: list[psutil.Process], timeout: float = 30.0) -> list[psutil.Process]:
    deadline = time.monotonic() + timeout
    while True:
        left = []
        for p in procs:
            try:
                if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                    left.append(p)
            except psutil.NoSuchProcess:
                pass
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.05)


@pytest.mark.parametrize("ctrl_c", [False, True], ids=["sigterm", "ctrl-c"])
def test_sigterm_stops_the_logger_and_the_replay_and_removes_the_temporary_folder(
        capture: Path, tmp_path: Path, ctrl_c: bool) -> None:
    """SIGTERM to hil-test alone, or SIGINT to its whole process group as Ctrl-C on a terminal sends it
    (the logger and the replay get it too)."""
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "hil-test", str(capture)], cwd=ROOT,
                            env={**os.environ, "TMPDIR": str(tmp_path)}, text=True, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        children = _children_once_replaying(proc, tmp_path)
        if ctrl_c:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, out + err
    assert err.strip().splitlines()[-1] == "navhil hil-test: interrupted" and "Traceback" not in err
    assert _still_running(children, timeout=0) == []  # stopped before it exited
    assert list(tmp_path.iterdir()) == []


def test_sigkill_takes_the_logger_and_the_replay_with_it(capture: Path, tmp_path: Path) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "hil-test", str(capture)], cwd=ROOT,
                            env={**os.environ, "TMPDIR": str(tmp_path)}, text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    children: list[psutil.Process] = []
    try:
        children = _children_once_replaying(proc, tmp_path)
        proc.kill()
        proc.wait(20)
        assert _still_running(children) == []
    finally:
        for p in _still_running(children, timeout=0):
            p.kill()
    # the logger, told by the parent-death signal (SIGTERM), finished its capture on the way out
    assert [p.name for p in tmp_path.glob("navhil-hil-*/*.mcap*")] == ["replayed.mcap"]
