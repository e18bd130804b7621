"""``[imu] noise = "auto"``: the live logger identifies the IMU's white noise at every standstill of a drive
(not only the first), writes the figures to ``/diagnostics`` and to the capture's metadata, and sets them
into the filters' process noise; ``"imu440"`` and a table of figures are checked like every other key."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from drivers import speed
from firmware_sim.streams import drive
from fusion.kf import ImuNoise
from tests.recorder_feed import play
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter
from tools.logger import fusion_setup
from tools.logger.recorder import Recorder, make_navigator

ROOT = Path(__file__).resolve().parents[1]
STOPS = """
name = "stops"
start = {lat = 31.9, lon = 118.8, height = 15.0, heading = 30.0, utc = "2019-05-14T09:00:00Z"}
segments = [{kind = "standstill", duration = 20}, {kind = "accelerate", speed = 12.0, accel = 1.5},
            {kind = "cruise", duration = 15}, {kind = "brake", speed = 0.0, accel = 2.0},
            {kind = "standstill", duration = 20}, {kind = "accelerate", speed = 10.0, accel = 1.5},
            {kind = "cruise", duration = 10}, {kind = "brake", speed = 0.0, accel = 2.0},
            {kind = "standstill", duration = 18}, {kind = "accelerate", speed = 8.0, accel = 1.0},
            {kind = "cruise", duration = 10}]
"""
H = math.sqrt(3600.0)


def test_the_noise_is_identified_at_every_stop_and_set_into_the_filter(tmp_path: Path) -> None:
    scenario = tmp_path / "stops.toml"
    scenario.write_text(STOPS)
    d = drive(str(scenario), seed=3)
    setup = fusion_setup.FusionSetup(speed.Ccvs1Speed(), "auto")
    nav = fusion_setup.navigator_with(make_navigator("kf"), setup)
    w = CaptureWriter(tmp_path / "stops.mcap", {"source": "test"})
    rec = Recorder(w, {n: d.devices[n]["baud"] for n in d.streams}, nav)
    play(rec, d, [])
    w.close()
    found = nav.noise_watch.found
    assert len(found) == 3  # the start, and the two stops on the way
    starts = [f.start for f in found]
    assert starts[0] < 5.0 and all(b > a + 30.0 for a, b in itertools.pairwise(starts))
    for f in found:  # the simulated unit: 1.0 m/s/sqrt(h) and 4.5 deg/sqrt(h) white noise
        assert f.end - f.start >= 8.0
        assert 0.7 < max(f.accel_vrw) * H < 1.4
        assert 3.2 < math.degrees(max(f.gyro_arw)) * H < 6.0
    # the latest figures are the filter's process noise (and a new window's)
    assert nav.kf1.noise == found[-1].noise and nav.config.imu == found[-1].noise
    assert nav.kf1.qc[6] == pytest.approx(found[-1].noise.gyro_arw ** 2)
    assert found[-1].noise.gyro_arw != ImuNoise().gyro_arw
    with Capture(tmp_path / "stops.mcap") as c:
        lines = [json.loads(m.message) for _, m in c.decoded("/diagnostics") if m.name == "fusion/imu_noise"]
        records = c.records("imu_noise")
    assert [x["standstill"] for x in lines] == [1, 2, 3]
    assert [x["start"] for x in lines] == starts
    assert [r["standstill"] for r in records] == [1, 2, 3]  # the metadata, each value JSON
    assert records[1]["gyro_arw_deg_sqrt_h"] == pytest.approx(lines[1]["gyro_arw_deg_sqrt_h"])


@pytest.mark.parametrize("noise, expected", [
    ('"datasheet"', "noise must be one of auto, imu440"),
    ("{accel_vrw_m_s_sqrt_h = 0.3}", "missing gyro_arw_deg_sqrt_h"),
    ("{accel_vrw_m_s_sqrt_h = 0.3, gyro_arw_deg_sqrt_h = -1.0}", "above 0"),
    ("{accel_vrw_m_s_sqrt_h = 0.3, gyro_arw_deg_sqrt_h = 1.0, arw = 2}", "unknown figure 'arw'"),
    ("3", "a string or a table"),
])
def test_a_bad_noise_setting_is_one_line(tmp_path: Path, noise: str, expected: str) -> None:
    rig = tmp_path / "rig.toml"
    rig.write_text(f'[imu]\nport = "{tmp_path / "no-such-port"}"\nnoise = {noise}\n')
    r = subprocess.run([sys.executable, "-m", "tools.cli", "log", "--config", str(rig), "-o",
                        str(tmp_path / "d.mcap")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and expected in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_given_figures_become_the_filter_noise() -> None:
    setup = fusion_setup.FusionSetup(speed.Ccvs1Speed(), {"accel_vrw_m_s_sqrt_h": 0.3,
                                                          "gyro_arw_deg_sqrt_h": 1.2, "gyro_bias_deg_h": 5.0})
    nav = fusion_setup.navigator_with(make_navigator("kf"), setup)
    assert nav.config.imu.accel_vrw == pytest.approx(0.3 / 60.0)
    assert nav.config.imu.gyro_arw == pytest.approx(math.radians(1.2) / 60.0)
    assert nav.config.imu.gyro_bias_sigma == pytest.approx(math.radians(5.0) / 3600.0)
    assert nav.config.imu.accel_bias_sigma == ImuNoise().accel_bias_sigma
    assert nav.noise_watch is None
