"""The IMU's noise identified at a standstill (``fusion.imu_noise``, ``navhil evaluate --imu-noise auto``):
the simulated IMU-440's own figures come back from its 45 s at the start of suburban, the stop ends where
the car sets off, and the evaluation says what it found."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from firmware_sim.streams import drive
from fusion.imu_noise import identify, still_span
from tools.capture.simulated import write_capture

ROOT = Path(__file__).resolve().parents[1]
HOUR = 3600.0


def test_the_simulated_units_white_noise_comes_back_from_its_first_standstill() -> None:
    d = drive("suburban", seed=3, duration=80, odometer=None)
    t, accel, gyro = d.imu.t, d.imu.accel, d.imu.gyro
    span = still_span(t, accel, gyro, 45.07, 100.0)  # where the navigator aligns, at the first fix
    assert span is not None
    assert span[0] == 0.0 and 45.0 < span[1] < 46.0  # suburban stands for 45 s, then accelerates
    found = identify(t, accel, gyro, span, 100.0)
    np.testing.assert_allclose(found.accel_vrw, 1.0 / math.sqrt(HOUR), rtol=0.2)  # 1 m/s/sqrt(h)
    np.testing.assert_allclose(found.gyro_arw, math.radians(4.5) / math.sqrt(HOUR), rtol=0.2)  # deg/sqrt(h)
    assert found.noise.gyro_arw == max(found.gyro_arw) and found.noise.accel_vrw == max(found.accel_vrw)


def test_a_stop_too_short_or_a_vehicle_already_moving_gives_nothing() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(3000) / 100.0
    accel = rng.normal(0.0, 0.1, (3000, 3)) + np.array([0.0, 0.0, -9.8])
    gyro = rng.normal(0.0, 0.01, (3000, 3))
    accel[500:, 0] += 1.5  # sets off after 5 s
    assert still_span(t, accel, gyro, 2.0, 100.0) is None  # 5 s at rest: too short
    accel[500:, 0] -= 1.5
    span = still_span(t, accel, gyro, 2.0, 100.0, moving=20.0)  # GPS saw it move at 20 s
    assert span is not None and span[0] == 0.0 and 19.5 < span[1] <= 20.0


def test_navhil_evaluate_identifies_the_noise_when_asked_and_says_what_it_found(tmp_path: Path) -> None:
    path = write_capture(drive("suburban", seed=3, duration=200), tmp_path / "s.mcap")
    r = subprocess.run([sys.executable, "-m", "tools.cli", "evaluate", str(path), "--methods", "kf",
                        "--outages", "120", "--imu-noise", "auto", "--json"], cwd=ROOT, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)["imu_noise"]
    assert got["identified"] and got["start"] == 0.0 and got["seconds"] > 40.0
    assert all(3.5 < v < 5.5 for v in got["gyro_arw_deg_sqrt_h"])
    assert "IMU noise identified at rest from 0.0 to" in r.stderr and "deg/sqrt(h)" in r.stderr
