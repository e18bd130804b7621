"""A unit's serial output: the plan's ``[outputs.gga]`` makes ``DIR/out-gga``, the foreign unit writes an
NMEA GGA sentence there after each fix (its own encoder), and the bench records the bytes as
``/out-gga/raw`` in RESULT.mcap with their arrival times, decodes them with the Superstar II's decoder
(``/out-gga/messages``) and checks them like a CAN output: one after each fix, within a few cm of it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.benchkit import PORTS, ROOT, run_with_foreign, scenario, serial_capture
from tools.capture.reader import Capture

PLAN = """
[outputs.gga]
device = "superstar2"

[[checks]]
name = "gga-after-fix"
output = "out-gga"
message = "GpsFrame"
after = "fix"
match_within = 5.0
lost_max = 0
within_m = 0.05

[[checks]]
name = "gga-rate"
output = "out-gga"
message = "any"
rate_hz = 1
rate_tolerance = 0.5
"""


def test_a_serial_output_is_recorded_decoded_and_checked(tmp_path: Path) -> None:
    capture = serial_capture(tmp_path / "c.mcap", scenario(2, 8.0, 10), 3, 6.0, fixes=True)
    rc, rep, err, _ = run_with_foreign(capture, tmp_path, PLAN, links=(*PORTS, "out-gga"))
    assert rc == 0, (rep["checks"], err)
    after, rate = rep["checks"]
    assert rate["passed"] and after["stimuli"] - 1 <= rate["count"] <= after["stimuli"], rate
    assert after["stimuli"] == after["matched"] >= 5 and after["distance_m"]["max"] < 0.05, after
    assert f"replay: out-gga {tmp_path / 'ports' / 'out-gga'}" in err
    with Capture(tmp_path / "result.mcap") as c:
        raw = b"".join(b for _, b in c.raw("out-gga"))
        decoded = list(c.decoded("/out-gga/messages"))
        topics = c.topics()
    lines = raw.split(b"\r\n")
    assert lines[-1] == b"" and len(lines) - 1 == after["stimuli"], raw  # every sentence, whole
    assert all(line.startswith(b"$GPGGA,") for line in lines[:-1])
    assert len(decoded) == after["stimuli"] and all(m["kind"] == "GpsFrame" for _, m in decoded), decoded[:2]
    assert topics["/out-gga/raw"][1] >= 1 and "/gps/fix" in topics  # the stimulus's own fixes stay apart


def test_an_output_needs_a_port_and_a_check_needs_its_decoder(tmp_path: Path) -> None:
    capture = serial_capture(tmp_path / "c.mcap", scenario(2), 1, 1.0)
    plan = tmp_path / "p.toml"
    cases = [
        ("[outputs.gga]\n", ["--imu", "/dev/null"], "no port for the output gga"),
        ("[outputs.gga]\n[[checks]]\noutput = \"out-gga\"\nmessage = \"any\"\n", ["--ports-dir", "x"],
         "has no device to decode it"),
        ("[outputs.gga]\ndevice = \"superstar2\"\n[[checks]]\noutput = \"out-gga\"\nmessage = \"ARI\"\n",
         ["--ports-dir", "x"], "unknown message 'ARI' for a serial output"),
        ("[outputs.\"a b\"]\n", ["--ports-dir", "x"], "an output's name"),
        ("", ["--ports-dir", "x", "--out-serial", "gga"], "must be NAME=PORT"),
    ]
    for text, args, expected in cases:
        plan.write_text(text)
        r = subprocess.run([sys.executable, "-m", "tools.cli", "replay", str(capture), "--plan", str(plan),
                            *args], cwd=ROOT, text=True, capture_output=True, timeout=60)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and expected in r.stderr, (text, r.stderr)
