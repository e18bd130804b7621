"""``navhil replay``, the HIL bench, as users run it: a real subprocess making ptys at DIR/*, a unit as
another real process opening them, real signals. The unit is a small logger written only against the
bench's contract (tests/foreign_unit.py) or navhil's own ``navhil log --can-out`` (the shipped plan).
What the bench sent is checked from RESULT.mcap. Timing is asserted only with wide margins (the machine
is shared): these tests catch a lost frame, a wrong match or a fault not applied, not a slow machine."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from drivers.frames import NO_FIX, GpsFrame
from firmware_sim.streams import drive
from tests.benchkit import (
    ROOT,
    foreign,
    replay,
    run_with_foreign,
    s1_packets,
    scenario,
    serial_capture,
    wait_links,
)
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter

SCENARIO = scenario(2, 8.0, 10)
SECONDS = 5.0
WIDE_MS = 2000.0  # p99 latency any unit stays under even on this shared machine: catches a stuck unit
MATCH_S = 5.0  # an output this late still matches its stimulus: losses counted are real ones, not load
ARI_CHECK = f"""
[[checks]]
name = "ari"
message = "ARI"
after = "imu440"
match_within = {MATCH_S}
lost_max = 0
latency_p99_ms = {WIDE_MS}
"""
VP1_CHECK = f"""
[[checks]]
name = "vp1"
message = "VP1"
after = "fix"
match_within = {MATCH_S}
lost_max = 0
latency_p99_ms = {WIDE_MS}
within_m = 0.05
"""


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    # the serial devices only: the units under test here read no vehicle bus (the CAN test makes its own)
    return serial_capture(tmp_path_factory.mktemp("bench") / "c.mcap", SCENARIO, 3, SECONDS, fixes=True)


def test_a_foreign_unit_answering_every_imu_sample_passes(capture: Path, tmp_path: Path) -> None:
    rc, rep, err, _ = run_with_foreign(capture, tmp_path, ARI_CHECK + VP1_CHECK)
    assert rc == 0, (rep, err)
    ari, vp1 = rep["checks"]
    with Capture(capture) as c:
        epochs = len(list(c.raw("superstar2")))  # one #20 with a fix a write
    assert vp1["stimuli"] == vp1["matched"] == epochs >= 5 and vp1["distance_m"]["max"] < 0.05, vp1
    n = s1_packets(capture)
    assert n == 501
    assert ari["stimuli"] == ari["matched"] == n and ari["lost"] == 0, ari
    assert 0 < ari["latency_ms"]["p50"] <= ari["latency_ms"]["p99"] < WIDE_MS
    assert rep["sent"]["imu440"]["sent"] == n and rep["passed"]
    for name in ("imu440", "superstar2", "kvh", "out-can"):
        assert f"replay: {name} {tmp_path / 'ports' / name}" in err  # the names are printed
    assert not any((tmp_path / "ports" / n).exists() for n in ("imu440", "out-can"))  # links removed
    with Capture(tmp_path / "result.mcap") as c:
        topics = c.topics()
        assert topics["/out-can/messages"][1] >= n  # every ARI the unit wrote is in the record
        assert topics["/imu440/raw"][1] == n  # the stimulus as sent
    suite = ET.parse(tmp_path / "junit.xml").getroot().find("testsuite")
    assert suite is not None and suite.get("tests") == "3" and suite.get("failures") == "0"


def test_faults_shape_what_is_sent_and_checks_judge_the_unit_around_them(capture: Path,
                                                                          tmp_path: Path) -> None:
    """The IMU line silent 1-2 s and the GPS in a tunnel 1-4 s: what went out (RESULT.mcap) has no IMU
    bytes in the first span and GPS epochs without a fix in the second; the unit keeps up outside the
    silence, comes back after it, and a check expecting 100 Hz during the silence fails."""
    plan = ARI_CHECK + """
[[faults]]
kind = "silence"
device = "imu440"
start = 1.0
duration = 1.0

[[faults]]
kind = "gps-outage"
start = 1.0
duration = 3.0

[[checks]]
name = "back-after-silence"
message = "ARI"
fault = "silence"
recover_s = 2.0

[[checks]]
name = "rate-through-silence"
message = "ARI"
window = "faults"
fault = "silence"
rate_hz = 100
"""
    rc, rep, err, _ = run_with_foreign(capture, tmp_path, plan)
    assert rc == 1, (rep, err)
    checks = {c["name"]: c for c in rep["checks"]}
    assert checks["ari"]["passed"] and checks["ari"]["stimuli"] == s1_packets(capture) - 100
    assert checks["back-after-silence"]["passed"] and checks["back-after-silence"]["recovered"]
    bad = checks["rate-through-silence"]
    # (a unit lagging on a busy machine may answer the last samples before the silence inside it)
    assert not bad["passed"] and bad["rate_hz"] < 10 and bad["failures"][0].startswith("rate "), bad
    suite = ET.parse(tmp_path / "junit.xml").getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "1"
    spans = {f["kind"]: (f["run_start"], f["run_end"]) for f in rep["faults"]}
    with Capture(tmp_path / "result.mcap") as c:
        faults = list(c.decoded("/faults/messages"))
        assert sorted(f["kind"] for _, f in faults) == ["gps-outage", "silence"]
        start = min(f["fields"]["run_start"] - t for t, f in faults)  # the run's start on the file's clock
        imu = [t + start for t, _ in c.raw("imu440")]
        a, b = spans["silence"]
        assert not [t for t in imu if a + 0.01 < t < b - 0.01]
        assert [t for t in imu if t < a] and [t for t in imu if t > b]
        gps = [f for f in c.frames(["superstar2"]) if isinstance(f, GpsFrame)]
        a, b = spans["gps-outage"]
        inside = [f for f in gps if a <= f.t + start < b]
        assert len(inside) == 3 and all(f.mode in NO_FIX for f in inside)  # epochs kept, no fix
        assert any(f.mode not in NO_FIX for f in gps if f.t + start > b)


def test_a_port_nobody_opens_fails_the_run_naming_it(capture: Path, tmp_path: Path) -> None:
    start = time.monotonic()
    proc = replay([str(capture), "--ports-dir", str(tmp_path / "ports"), "--open-timeout", "1"])
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, out + err
    assert f"nobody opened {tmp_path / 'ports' / 'imu440'}" in out
    assert time.monotonic() - start < 40


def test_a_unit_that_dies_mid_run_ends_it_and_the_record_is_kept(capture: Path, tmp_path: Path) -> None:
    rc, rep, _, unit = run_with_foreign(capture, tmp_path, ARI_CHECK, unit_args=("--die-after", "2.5"))
    assert unit.returncode == 3
    assert rc == 1 and not rep["passed"] and not rep["finished"], rep
    assert any("the unit holding" in p and "ended" in p for p in rep["problems"]), rep["problems"]
    assert rep["sent"]["imu440"]["sent"] < s1_packets(capture) - 100  # it stopped soon after
    with Capture(tmp_path / "result.mcap") as c:
        assert c.topics()["/out-can/messages"][1] > 50  # what the unit said before it died


def test_sigint_ends_the_run_and_still_writes_the_report(capture: Path, tmp_path: Path) -> None:
    ports = tmp_path / "ports"
    status = tmp_path / "status.txt"
    with open(status, "w") as err_file:
        proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "replay", str(capture), "--ports-dir",
                                 str(ports), "-o", str(tmp_path / "r.mcap"), "--json"], cwd=ROOT, text=True,
                                stdout=subprocess.PIPE, stderr=err_file)
    wait_links(ports, proc)
    unit = foreign(ports)
    try:
        deadline = time.monotonic() + 60
        while "replay: 1 s" not in status.read_text():  # the replay is under way: status lines come
            assert time.monotonic() < deadline and proc.poll() is None, status.read_text()
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        unit.send_signal(signal.SIGINT)
        unit.wait(10)
    assert proc.returncode == 1, out + status.read_text()
    rep = json.loads(out)
    assert rep["interrupted"] and "interrupted" in rep["problems"]
    with Capture(tmp_path / "r.mcap") as c:
        assert c.complete and c.topics()["/imu440/raw"][1] > 0


def test_the_gateway_plan_certifies_navhil_logs_j1939_output_under_serial_faults(capture: Path,
                                                                                  tmp_path: Path) -> None:
    """The shipped plan: the bench starts ``navhil log --can-out`` on its ports; the logger sets its
    devices up (they answer), then every IMU sample comes back as ARI and ACCS; with the GPS in a tunnel
    and the compass line corrupted, the IMU's frames still all come back."""
    shipped = (ROOT / "docs" / "plans" / "gateway-j1939.toml").read_text()
    # the certification's time limits are for a quiet machine: here only wide ones (a shared machine)
    wide = shipped.replace("latency_p99_ms = 20.0", f"latency_p99_ms = {WIDE_MS}")
    wide = wide.replace("latency_max_ms = 200.0", "latency_max_ms = 5000.0")
    wide = wide.replace("max_gap_ms = 100", "max_gap_ms = 1000").replace("rate_tolerance = 0.1",
                                                                         "rate_tolerance = 0.5")
    wide = wide.replace('after = "imu440"', f'after = "imu440"\nmatch_within = {MATCH_S}')
    assert wide.count(f"latency_p99_ms = {WIDE_MS}") == 2 and "max_gap_ms = 1000" in wide
    assert wide.count("match_within") == 2 and "rate_tolerance = 0.5" in wide
    plan = tmp_path / "gateway.toml"
    plan.write_text(wide + """
[[faults]]
kind = "gps-outage"
start = 1.0
duration = 2.0

[[faults]]
kind = "corrupt"
device = "kvh"
start = 0.5
duration = 3.0
rate = 0.01
seed = 7
""")
    proc = replay([str(capture), "--ports-dir", str(tmp_path / "ports"), "--plan", str(plan), "--json",
                   "-o", str(tmp_path / "r.mcap")])
    out, err = proc.communicate(timeout=300)
    rep = json.loads(out)
    assert proc.returncode == 0, (rep["checks"], err)
    n = s1_packets(capture)
    for c in rep["checks"]:
        assert c["passed"] and c["matched"] == c["stimuli"] == n, c
    for device in ("imu440", "superstar2", "kvh"):
        assert rep["sent"][device]["commands"] > 0 and rep["sent"][device]["replies"] > 0, device
    assert (tmp_path / "r.png").stat().st_size > 0


def test_can_frames_reach_the_units_slcan_end_with_the_can_faults(tmp_path: Path) -> None:
    """A capture with /can/raw: its frames reach DIR/can (python-can's slcan) but for the span the plan
    drops them all, with a babbling node's frames in another span; error frames, which slcan cannot
    carry, are counted as skipped. The test itself is the unit here."""
    import can
    import serial

    d = drive(SCENARIO, seed=3, duration=3.0, odometer=None)
    path = tmp_path / "can.mcap"
    meta = {"devices": {"imu440": d.devices["imu440"], "can": {"bus": "slcan:/dev/ttyACM0@250000"}}}
    with CaptureWriter(path, meta) as w:
        for t, data in d.streams["imu440"]:
            w.raw("imu440", t, data)
        for k in range(150):  # a frame every 20 ms
            w.can(0.02 * k, can.Message(arbitration_id=0x18FEF100 | 0x90, data=bytes([k % 256]) * 8,
                                        is_extended_id=True))
    plan = tmp_path / "plan.toml"
    plan.write_text("""
[[faults]]
kind = "can-drop"
start = 1.0
duration = 0.5
rate = 1.0

[[faults]]
kind = "babble"
start = 2.0
duration = 0.2
load = 0.05
id = 1

[[faults]]
kind = "can-error"
start = 0.2
duration = 0.5
rate = 20
seed = 4
""")
    ports = tmp_path / "ports"
    proc = replay([str(path), "--ports-dir", str(ports), "--plan", str(plan), "--json"])
    wait_links(ports, proc, ("imu440", "can", "out-can"))
    got: list[can.Message] = []
    imu = serial.Serial(str(ports / "imu440"), 115200, timeout=0)
    bus = can.Bus(interface="slcan", channel=str(ports / "can"), bitrate=250000, sleep_after_open=0)
    try:
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            try:
                imu.read(4096)
                m = bus.recv(0.05)
            except (can.CanError, serial.SerialException):
                break  # the run is over: the bench closed its ends
            if m is not None:
                got.append(m)
        out, err = proc.communicate(timeout=30)
    finally:
        imu.close()
        try:
            bus.shutdown()
        except (can.CanError, serial.SerialException, OSError):
            pass  # the bench closed its end first
    assert proc.returncode == 0, out + err
    rep = json.loads(out)
    data = [bytes(m.data)[0] for m in got if m.arbitration_id == 0x18FEF190]
    expected = [k % 256 for k in range(150) if not 1.0 <= 0.02 * k < 1.5]
    assert data == expected
    babble = [m for m in got if m.arbitration_id == 1 and not m.is_extended_id]
    assert len(babble) == int(0.2 / (111 / (0.05 * 250_000)))
    errors = rep["sent"]["can"]["skipped"]
    assert errors > 0 and rep["sent"]["can"]["sent"] == len(expected) + len(babble) + errors


def test_device_paths_play_at_once_and_loop(capture: Path) -> None:
    """``--imu/--gps/--compass`` paths (here pty slaves the test holds the other ends of): the replay
    starts without waiting for anyone, and ``--loop 2`` plays the window twice, byte for byte."""
    from hil.vserial import PtyPair
    from tests.benchkit import drain

    ptys = {d: PtyPair() for d in ("imu440", "superstar2", "kvh")}
    try:
        proc = replay([str(capture), "--imu", ptys["imu440"].path, "--gps", ptys["superstar2"].path,
                       "--compass", ptys["kvh"].path, "--json", "--loop", "2", "--to", "1"])
        got = drain(proc, {d: p.master for d, p in ptys.items()})
        out, err = proc.communicate(timeout=30)
    finally:
        for p in ptys.values():
            p.close()
    assert proc.returncode == 0, out + err
    rep = json.loads(out)
    with Capture(capture) as c:
        first = min(next(c.raw(d))[0] for d in ptys)  # the window is from the capture's start
        for d in ptys:
            once = b"".join(b for t, b in c.raw(d) if t < first + 1.0)
            assert got[d] == once * 2, d
            assert rep["sent"][d]["sent"] == 2 * rep["sent"][d]["scheduled"]


def test_devices_plays_the_serial_devices_of_a_capture_with_a_vehicle_bus(tmp_path: Path) -> None:
    """A simulated drive carries the wheel speed on /can/raw; ``--devices`` leaves it out, so a unit
    reading only the serial devices is all the run waits for, and DIR/can is never made."""
    from tools.capture.simulated import write_capture

    path = write_capture(drive(SCENARIO, seed=3, duration=2.0), tmp_path / "c.mcap")
    with Capture(path) as c:
        assert "can" in c.raw_devices()
    rc, rep, err, _ = run_with_foreign(path, tmp_path, ARI_CHECK, "--devices", "imu440,superstar2,kvh")
    assert rc == 0, (rep, err)
    assert sorted(rep["sent"]) == ["imu440", "kvh", "superstar2"] and "replay: can " not in err
    assert rep["checks"][0]["matched"] == s1_packets(path) > 100
