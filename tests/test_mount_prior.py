"""The vehicle's mount known before the drive (``vehicle_mount_deg`` in a capture's metadata, ``NavConfig.
vehicle_mount``): the vehicle constraints hold from the first minute instead of waiting for the drive's
own estimate (60 fixes above 5 m/s), and that estimate still replaces it later."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_sim.streams import drive
from fusion.constraints import MountEstimator
from fusion.ins import dcm
from tools.capture.simulated import write_capture

ROOT = Path(__file__).resolve().parents[1]
EARLY = "90"  # s: 45 s of GPS before it, fewer fixes above 5 m/s than the drive's own mount estimate needs


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mount")
    d = drive("suburban", seed=1, duration=200)
    told = dataclasses.replace(d, metadata={**d.metadata, "vehicle_mount_deg": [0.0, 0.0]})
    return write_capture(d, folder / "plain.mcap"), write_capture(told, folder / "told.mcap")


def evaluate(path: Path, methods: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "tools.cli", "evaluate", str(path), "--methods", methods,
                        "--outages", EARLY, "--json"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)["mean"]


def test_a_known_mount_puts_the_constraints_to_work_in_the_first_minute(captures) -> None:
    plain, told = captures
    before, after = evaluate(plain, "kf,kf-nhc"), evaluate(told, "kf,kf-nhc")
    assert before["kf"] == after["kf"]  # the KF has no constraints to start
    assert abs(before["kf-nhc"]["rms"] - before["kf"]["rms"]) < 0.05 * before["kf"]["rms"]  # not yet
    assert after["kf-nhc"]["rms"] < 0.9 * before["kf-nhc"]["rms"]  # seed 1: 22.2 against 27.2 m


def test_the_drive_replaces_the_prior_with_its_own_estimate() -> None:
    est = MountEstimator(min_samples=10, prior=(0.0, math.radians(3.0)))
    np.testing.assert_allclose(est.angles, (0.0, math.radians(3.0)), atol=1e-12)
    nav = np.zeros(16)
    nav[6] = 1.0  # the identity attitude: body axes along east, north, up
    nav[3:6] = dcm(nav) @ [10.0, 0.0, 0.0]  # moving straight along body x
    for _ in range(10):
        est.add(nav)
    np.testing.assert_allclose(est.angles, (0.0, 0.0), atol=1e-9)
