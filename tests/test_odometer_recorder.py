"""The live logger fuses the vehicle's wheel speed: the recorder's step functions, fed a simulated drive's
serial reads and its CAN bus in arrival order as the port readers would, hand the CCVS1 frames to a
navigator of an ``-odo`` method, which uses them; a method without the aid passes them by. The aid's
counts and learned scale factor go to ``/diagnostics`` at the end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from firmware_sim.streams import drive
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter
from tools.logger.recorder import Recorder, make_navigator

SECONDS = 150.0  # the car drives off at about 45 s; two minutes of driving teach the scale factor


@pytest.fixture(scope="module")
def suburban():
    return drive("suburban", seed=1, duration=SECONDS)


def _record(d, method: str, path: Path) -> Recorder:
    nav = make_navigator(method)
    w = CaptureWriter(path, {"source": "test"})
    rec = Recorder(w, {n: d.devices[n]["baud"] for n in d.streams}, nav)
    events = [(t, 0, n, data) for n, schedule in d.streams.items() for t, data in schedule]
    events += [(t, 1, "can", msg) for t, msg in d.bus]
    for t, kind, name, payload in sorted(events, key=lambda e: (e[0], e[1])):
        if kind == 0:
            rec.raw(name, t, payload)
        else:
            rec.can(t, payload)
        rec.fuse(t)
    rec.finish()
    w.close()
    return rec


def test_an_odo_method_fuses_the_wheel_speed_live(suburban, tmp_path: Path) -> None:
    rec = _record(suburban, "kf-nhc-odo", tmp_path / "odo.mcap")
    aid = rec.navigator.parts.corrector.odometer
    assert aid.accepted["kf1"] > 100  # the wheel speed reached the filter through the recorder
    truth = suburban.metadata["odometer"]["scale_factor"]
    assert abs(aid.estimator.scale_factor - truth) < 0.003
    with Capture(tmp_path / "odo.mcap") as c:
        logs = [m for _, m in c.decoded("/diagnostics") if m.name == "fusion/odometer"]
    assert len(logs) == 1 and json.loads(logs[0].message)["accepted"] == aid.accepted


def test_a_method_without_the_aid_passes_the_wheel_speed_by(suburban, tmp_path: Path) -> None:
    rec = _record(suburban, "kf-nhc", tmp_path / "nhc.mcap")
    assert rec.solutions > 1000 and rec.frames["can"] > 1000
    assert getattr(rec.navigator.parts.corrector, "odometer", None) is None
