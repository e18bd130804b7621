"""``[mount]`` in rig.toml and the mount state file: a mount given in the configuration, or the estimate the
logger saved at the end of its previous run, is the vehicle constraints' mount from the start of the next
run, and ``MountEstimator`` refines it during the drive."""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from drivers import speed
from firmware_sim.streams import drive
from tools.capture.reader import Capture
from tools.capture.simulated import write_capture
from tools.logger import fusion_setup
from tools.logger.recorder import make_navigator

ROOT = Path(__file__).resolve().parents[1]
SAVED = re.compile(r"saved the vehicle mount \(pitch (\S+), yaw (\S+) deg, (\d+) fixes")


def _log(hint: list[str], out: Path, rig: Path) -> subprocess.CompletedProcess:
    args = list(hint)
    args[args.index("-o") + 1] = str(out)
    return subprocess.run([sys.executable, "-m", "tools.cli", "log", *args, "--config", str(rig), "--method",
                           "kf-nhc", "--quiet", "--duration", "4"], cwd=ROOT, capture_output=True, text=True,
                          timeout=180)


def test_the_second_run_starts_with_the_mount_the_first_saved(tmp_path: Path) -> None:
    first, second = tmp_path / "first.toml", tmp_path / "second.toml"
    first.write_text('[mount]\npitch_deg = 1.5\nyaw_deg = -2.0\nstate = "mount.json"\n')
    second.write_text('[mount]\nstate = "mount.json"\n')  # no mount given: the saved one
    state = tmp_path / "mount.json"
    folder = tmp_path / "ports"
    sim = subprocess.Popen([sys.executable, "-m", "tools.cli", "simulate", "suburban", "--live",
                            "--ports-dir", str(folder)], cwd=ROOT, text=True, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE)
    try:
        assert sim.stdout is not None
        hint = next(line for line in sim.stdout if line.startswith("log it with: navhil log "))
        args = hint.removeprefix("log it with: navhil log ").split()
        r1 = _log(args, tmp_path / "one.mcap", first)
        assert r1.returncode == 0, r1.stderr
        assert "vehicle mount from the configuration: pitch 1.50, yaw -2.00 deg" in r1.stderr
        saved = json.loads(state.read_text())
        assert saved["vehicle_mount_deg"] == pytest.approx([1.5, -2.0]) and saved["given_deg"] == [1.5, -2.0]
        assert SAVED.search(r1.stderr)
        r2 = _log(args, tmp_path / "two.mcap", second)
        assert r2.returncode == 0, r2.stderr
        told = f"vehicle mount from {state} (the previous run's estimate): pitch 1.50, yaw -2.00 deg"
        assert told in r2.stderr
    finally:
        sim.send_signal(signal.SIGINT)
        try:
            sim.communicate(timeout=30)
        finally:
            sim.kill()
    for path, origin in ((tmp_path / "one.mcap", "config"), (tmp_path / "two.mcap", str(state))):
        with Capture(path) as c:
            # what navhil evaluate starts the same navigator from
            assert c.metadata["vehicle_mount_deg"] == pytest.approx([1.5, -2.0])
            assert c.metadata["fusion"]["mount_from"] == origin
            logs = [m.message for _, m in c.decoded("/diagnostics") if m.name == "fusion/mount"]
        assert len(logs) == 1 and SAVED.search(logs[0])


@pytest.fixture(scope="module")
def suburban(tmp_path_factory):
    from tools.capture.evaluation import load

    path = write_capture(drive("suburban", seed=1, duration=240), tmp_path_factory.mktemp("m") / "s.mcap")
    frames, _, config = load(path)
    return frames, config


def _run(frames, setup: fusion_setup.FusionSetup):
    nav = fusion_setup.navigator_with(make_navigator("kf-nhc"), setup)
    for f in frames:
        nav.step(f)
    nav.finish()
    return nav


def test_the_drive_refines_the_saved_mount_and_the_next_state_holds_it(suburban, tmp_path: Path) -> None:
    frames, _ = suburban
    state = tmp_path / "drive.navhil-state.json"
    state.write_text(json.dumps({"vehicle_mount_deg": [0.0, 1.0], "mounting": None, "given_deg": None}))
    setup = fusion_setup.from_config(None, tmp_path / "drive.mcap", None)  # the default state beside it
    assert setup.state == state and setup.mount_deg == (0.0, 1.0) and setup.mount_from == str(state)
    nav = _run(frames, setup)
    fit = nav.parts.corrector.mount_fit
    assert fit.samples >= fit.min_samples  # the drive's own fixes above 5 m/s replaced the prior
    told = fusion_setup.save_state(setup, nav, tmp_path / "drive.mcap")
    assert told is not None and f"{fit.samples} fixes of this drive" in told
    again = json.loads(state.read_text())
    assert again["samples"] == fit.samples and again["given_deg"] is None
    assert again["vehicle_mount_deg"] == pytest.approx([math.degrees(a) for a in fit.angles])
    # refined: moved from the prior towards what the drive alone estimates (measured through an INS the
    # constraints held to the prior, it does not get all the way there)
    own = math.degrees(_run(frames, fusion_setup.FusionSetup(speed.Ccvs1Speed())).parts.corrector
                       .mount_fit.angles[1])
    yaw = again["vehicle_mount_deg"][1]
    assert abs(yaw - 1.0) > 0.5 and abs(yaw - own) < abs(1.0 - own)


def test_a_state_for_another_installation_is_set_aside(tmp_path: Path) -> None:
    state = tmp_path / "s.json"
    state.write_text(json.dumps({"vehicle_mount_deg": [0.5, 1.0], "mounting": None, "given_deg": [0.0, 0.0]}))
    assert fusion_setup.read_state(state, None, (0.0, 0.0)) == ((0.5, 1.0), None)  # refined from that mount
    assert fusion_setup.read_state(state, None, None) == ((0.5, 1.0), None)  # no mount given: the estimate
    mount, note = fusion_setup.read_state(state, None, (0.0, 4.0))  # the installation was measured anew
    assert mount is None and "another [mount]" in note
    mount, note = fusion_setup.read_state(state, [[1, 0, 0], [0, -1, 0], [0, 0, -1]], None)
    assert mount is None and "another IMU mounting" in note
    state.write_text("{not json")
    mount, note = fusion_setup.read_state(state, None, None)
    assert mount is None and "does not read" in note
    assert fusion_setup.read_state(tmp_path / "none.json", None, None) == (None, None)
