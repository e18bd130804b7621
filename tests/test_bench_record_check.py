"""The plan keys hil-test's plan needs, as ``navhil replay`` users reach them: a unit command whose
``{DEVICE?FLAG}`` items drop the flag and its value for a device not played (``{baud[DEVICE]}`` the
played one's line rate), and a ``record`` check comparing the unit's own capture with what the bench
sent, in the JSON, the table and the JUnit XML. A mistake in either is one line and exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from firmware_sim.streams import drive
from tests.benchkit import ROOT, scenario, serial_capture
from tools.bench import plan as plans
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter

SHIPPED = ROOT / "docs" / "plans" / "hil-test.toml"


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    return serial_capture(tmp_path_factory.mktemp("rec") / "c.mcap", scenario(2, 8.0, 4), 5, 3.0)


def navhil(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", "replay", *args], cwd=ROOT, text=True,
                          capture_output=True, timeout=timeout)


def test_the_logger_records_what_the_bench_sent_of_the_devices_played(capture: Path, tmp_path: Path) -> None:
    """The shipped hil-test plan through ``navhil replay --devices imu440,kvh``: the logger is started
    without --gps (its pair dropped), records both ports whole; the record check says so per device."""
    r = navhil(str(capture), "--plan", str(SHIPPED), "--devices", "imu440,kvh", "--json", "--junit",
               str(tmp_path / "j.xml"), "-o", str(tmp_path / "result.mcap"))
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout)
    (check,) = rep["checks"]
    assert check["name"] == "recorded" and check["passed"] and check["failures"] == []
    assert set(check["devices"]) == {"imu440", "kvh"}  # the logger had no GPS port: it was not played
    with Capture(tmp_path / "result.mcap") as c:  # what went out, as recorded beside the unit's output
        sent = {d: len(list(c.frames([d]))) for d in ("imu440", "kvh")}
    for d, got in check["devices"].items():
        assert got["sent"] == got["received"] == sent[d] > 0, (d, got)
        assert (got["lost"], got["duplicated"], got["altered"]) == (0, 0, 0) and got["problems"] == []
    assert check["count"] == sum(sent.values())
    suite = ET.parse(tmp_path / "j.xml").getroot().find("testsuite")
    assert suite is not None and suite.get("tests") == "2" and suite.get("failures") == "0"
    table = navhil(str(capture), "--plan", str(SHIPPED), "--devices", "imu440")
    assert table.returncode == 0, table.stdout + table.stderr
    lines = table.stdout.splitlines()
    assert any(ln.startswith("recorded") and ln.endswith(": ok") for ln in lines), table.stdout
    assert any(ln.split()[:1] == ["imu440"] and ln.startswith("  ") for ln in lines), table.stdout


def test_a_record_the_unit_did_not_write_fails_the_check(capture: Path, tmp_path: Path) -> None:
    """The logger writes replayed.mcap; a plan looking for another file fails its record check (exit 1),
    saying why, in the JSON and as a JUnit failure."""
    record = 'record = "{workdir}/replayed.mcap"'
    text = SHIPPED.read_text().replace(record, record.replace("replayed", "other"))
    assert text.count("other.mcap") == 1
    plan = tmp_path / "p.toml"
    plan.write_text(text)
    r = navhil(str(capture), "--plan", str(plan), "--devices", "imu440", "--json", "--junit",
               str(tmp_path / "j.xml"))
    assert r.returncode == 1, r.stdout + r.stderr
    rep = json.loads(r.stdout)
    assert rep["finished"] and not rep["passed"]
    (check,) = rep["checks"]
    assert not check["passed"] and check["devices"] == {}
    assert len(check["failures"]) == 1 and "cannot read the unit's record" in check["failures"][0]
    suite = ET.parse(tmp_path / "j.xml").getroot().find("testsuite")
    assert suite is not None and suite.get("failures") == "1"
    case = next(c for c in suite.iter("testcase") if c.get("name") == "recorded")
    failure = case.find("failure")
    assert failure is not None and "cannot read the unit's record" in (failure.get("message") or "")


def test_frames_the_unit_did_not_record_are_counted_against_the_limits(tmp_path: Path) -> None:
    """A record check over a capture that is not the unit's: every frame sent is missing from it (lost)
    and its own are altered; with lost_max and altered_max above those counts the check passes, at
    their default of 0 it fails naming each count."""
    d = drive(scenario(2), seed=2, duration=2.0, odometer=None)
    path = tmp_path / "imu.mcap"
    with CaptureWriter(path, {"devices": {"imu440": d.devices["imu440"]}}) as w:
        for t, data in d.streams["imu440"]:
            w.raw("imu440", t, data)
    other = tmp_path / "other.mcap"  # the same device's bytes a second later: none is what was sent
    with CaptureWriter(other, {"devices": {"imu440": d.devices["imu440"]}}) as w:
        for t, data in drive(scenario(2), seed=9, duration=1.0, odometer=None).streams["imu440"]:
            w.raw("imu440", t, data)
    base = SHIPPED.read_text().replace('record = "{workdir}/replayed.mcap"', f'record = "{other}"')
    for limits, rc in (("", 1), ("lost_max = 100000\naltered_max = 100000\n", 0)):
        plan = tmp_path / "p.toml"
        plan.write_text(base + limits)
        r = navhil(str(path), "--plan", str(plan), "--json")
        assert r.returncode == rc, r.stdout + r.stderr
        (check,) = json.loads(r.stdout)["checks"]
        imu = check["devices"]["imu440"]
        assert imu["sent"] > imu["received"] > 0 and imu["lost"] > 0 and imu["duplicated"] == 0
        if rc:
            assert imu["problems"] == [f"{imu['lost']} lost", f"{imu['altered']} altered"] or \
                imu["problems"] == [f"{imu['lost']} lost"], imu
            assert check["failures"] == [f"imu440: {p}" for p in imu["problems"]]
        else:
            assert imu["problems"] == [] and check["passed"]


BAD = {
    "unknown placeholder": ('command = ["{pyhton}", "x"]', "unknown placeholder {pyhton}"),
    "baud without a device": ('command = ["x", "{baud}"]', "unknown placeholder {baud}"),
    "baud of an unknown device": ('command = ["x", "{baud[gps]}"]', "unknown placeholder {baud[gps]}"),
    "a flag of an unknown device": ('command = ["x", "{gps?--gps}", "p"]', "unknown device 'gps'"),
    "a flag with nothing after it": ('command = ["x", "{kvh?--compass}"]', "is last"),
    "a placeholder in ready": ('command = ["x"]\nready = "{tmp}/x"', "unknown placeholder {tmp}"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_unit_command_is_one_line_and_exit_2(case: str, capture: Path, tmp_path: Path) -> None:
    unit, expected = BAD[case]
    plan = tmp_path / "p.toml"
    plan.write_text(f"[unit]\n{unit}\n")
    r = navhil(str(capture), "--plan", str(plan), timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and expected in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


BAD_CHECKS = {
    "a record check with a message": ('record = "x.mcap"\nmessage = "ARI"',
                                      "message is not for a record check"),
    "a placeholder in record": ('record = "{work}/x.mcap"', "unknown placeholder {work}"),
    "altered_max without record": ('message = "ARI"\naltered_max = 1', "altered_max needs record"),
    "a negative limit": ('record = "x.mcap"\nlost_max = -1', "lost_max must be at least 0"),
}


@pytest.mark.parametrize("case", sorted(BAD_CHECKS))
def test_a_bad_record_check_is_one_line_and_exit_2(case: str, capture: Path, tmp_path: Path) -> None:
    body, expected = BAD_CHECKS[case]
    plan = tmp_path / "p.toml"
    plan.write_text(f"[[checks]]\n{body}\n")
    r = navhil(str(capture), "--plan", str(plan), "--ports-dir", str(tmp_path / "ports"), timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and expected in r.stderr, r.stderr


def test_a_device_value_named_outside_its_flag_is_one_line_when_the_device_is_not_played(
        capture: Path, tmp_path: Path) -> None:
    """``{baud[superstar2]}`` given plainly, not after ``{superstar2?...}``, with the GPS not played: the
    bench cannot fill it in and says so before the unit starts; nothing is left in the ports folder."""
    plan = tmp_path / "p.toml"
    plan.write_text('[unit]\ncommand = ["{python}", "-c", "pass", "{baud[superstar2]}"]\n')
    r = navhil(str(capture), "--plan", str(plan), "--devices", "imu440", timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith("navhil replay: unit.command:")
    assert "superstar2, which is not played" in r.stderr and not (tmp_path / "ports").exists()


def test_unit_command_fills_in_the_devices_played() -> None:
    command = ("{python}", "{imu440?--imu}", "{ports}/imu440", "{imu440?--imu-baud}", "{baud[imu440]}",
               "{kvh?--compass}", "{ports}/kvh", "{can?--can}", "slcan:{ports}/can@{baud[can]}", "-o",
               "{workdir}/x.mcap")
    values = {"python": "py", "ports": "/p", "workdir": "/w"}
    assert plans.unit_command(command, values, {"imu440": 57600, "can": 250000}) == [
        "py", "--imu", "/p/imu440", "--imu-baud", "57600", "--can", "slcan:/p/can@250000", "-o", "/w/x.mcap"]
    assert plans.unit_command(command, values, {}) == ["py", "-o", "/w/x.mcap"]
