"""The vehicle's wheel speed: simulated with a real signal's errors (``firmware_sim.odometer``), recorded on
``/can/raw`` by ``navhil simulate``, and fused by the ``-odo`` methods (``fusion.odometer``): its scale
factor learned while GPS is up, a faulty signal rejected, a capture without it refused in one line, and
the methods without it unchanged by its presence."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers.frames import MessageFrame
from firmware_sim.odometer import KMH, ODOMETER, messages, slip, wheel_speeds
from firmware_sim.streams import drive
from firmware_sim.trajectory import generate
from fusion import outages
from fusion.navigator import Navigator
from tools.capture.evaluation import load
from tools.capture.reader import Capture
from tools.capture.simulated import write_capture

ROOT = Path(__file__).resolve().parents[1]
SECONDS = 420  # of suburban: two outages fit, at 141 s and 300 s
STARTS = "141,300"


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=900)


@pytest.fixture(scope="module")
def truth():
    return generate("suburban", 100.0)


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    """The first SECONDS of suburban seed 1 as ``navhil simulate`` writes it, and the same drive with a
    vehicle bus that carries no wheel speed."""
    folder = tmp_path_factory.mktemp("odo")
    with_odo = folder / "suburban.mcap"
    r = cli("simulate", "suburban", "--seed", "1", "--duration", str(SECONDS), "-o", str(with_odo),
            "--no-progress")
    assert r.returncode == 0, r.stderr
    without = write_capture(drive("suburban", seed=1, duration=SECONDS, odometer=None), folder / "none.mcap")
    return with_odo, without


def test_the_signal_has_a_real_wheel_speeds_errors(truth) -> None:
    w = wheel_speeds(truth, seed=7)
    assert abs(w.scale_factor) <= ODOMETER.scale and ODOMETER.latency[0] <= w.latency <= ODOMETER.latency[1]
    np.testing.assert_allclose(np.diff(w.t), 0.1, atol=1e-9)  # 10 Hz
    steps = w.speed / (KMH / 256.0)
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)  # 1/256 km/h
    v = np.interp(w.t - w.latency, truth.t, truth.speed)
    assert np.all(w.speed[v < ODOMETER.cutoff] == 0.0) and np.any(v < ODOMETER.cutoff)
    a = np.interp(w.t - w.latency, truth.t, np.gradient(truth.speed, truth.t))
    cruise = (np.abs(a) < 0.05) & (v > 5.0)
    err = w.speed[cruise] - (1.0 + w.scale_factor) * v[cruise]
    assert abs(err.mean()) < 0.01 and err.std() < 1.5 * ODOMETER.noise  # scaled, late, a little noise
    hard = (a < -3.0) & (v > 3.0)  # hard braking: the wheels turn slower than the road goes by
    assert hard.sum() > 5
    ratio = w.speed[hard] / ((1.0 + w.scale_factor) * v[hard]) - 1.0
    assert np.median(ratio) < -0.015 and slip(np.array([-4.0]))[0] < -0.015


def test_the_same_seed_gives_the_same_signal_and_the_other_sensors_keep_their_values() -> None:
    a, b = drive("suburban", seed=4, duration=60), drive("suburban", seed=4, duration=60)
    none = drive("suburban", seed=4, duration=60, odometer=None)
    assert [(t, m.data) for t, m in a.bus] == [(t, m.data) for t, m in b.bus] and 599 <= len(a.bus) <= 600
    assert none.bus == () and "odometer" not in none.metadata
    for field in ("imu", "gps", "compass"):
        for x, y in zip(vars(getattr(a, field)).values(), vars(getattr(none, field)).values(), strict=True):
            np.testing.assert_array_equal(x, y)
    assert a.streams == none.streams
    other = drive("suburban", seed=5, duration=60)
    assert other.metadata["odometer"]["scale_factor"] != a.metadata["odometer"]["scale_factor"]


def test_navhil_simulate_records_the_wheel_speed_on_can_raw(captures, truth) -> None:
    path, _ = captures
    with Capture(path) as c:
        meta = c.metadata["odometer"]
        assert "CCVS1" in meta["signal"] and meta["rate_hz"] == 10.0
        assert abs(meta["scale_factor"]) <= 0.03 and 0.02 <= meta["latency_s"] <= 0.08
        assert abs(len(list(c.raw("can"))) - 10 * SECONDS) <= 1
        speeds = [f for f in c.frames(["can"]) if type(f) is MessageFrame and f.kind == "CCVS1"]
        stored = list(c.decoded("/j1939/messages"))
    d = drive("suburban", seed=1, duration=SECONDS)
    expected = [m for _, m in d.bus]
    assert len(speeds) == len(expected) == len(stored)
    sent = wheel_speeds(d.trajectory, seed=int(np.random.SeedSequence(1).generate_state(4)[3]))
    np.testing.assert_allclose([f.fields["wheel_speed"] for f in speeds], sent.speed)
    assert sent.scale_factor == meta["scale_factor"]
    assert [m.data for _, m in messages(sent)] == [m.data for m in expected]


def test_an_odo_method_on_a_capture_without_wheel_speed_is_one_line(captures) -> None:
    _, without = captures
    r = cli("evaluate", str(without), "--methods", "kf,kf-nhc-odo", "--outages", STARTS)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith("navhil evaluate: ") and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "no wheel speed" in r.stderr and "kf-nhc-odo" in r.stderr


def test_the_wheel_speed_keeps_the_constrained_kf_near_the_truth_and_changes_no_other_method(captures
                                                                                             ) -> None:
    with_odo, without = captures
    got = {}
    for path in (with_odo, without):
        methods = "kf,kf-nhc,kf-nhc-odo" if path == with_odo else "kf,kf-nhc"
        r = cli("evaluate", str(path), "--methods", methods, "--outages", STARTS, "--json")
        assert r.returncode == 0, r.stderr
        got[path] = json.loads(r.stdout)
    a, b = got[with_odo], got[without]
    for m in ("kf", "kf-nhc"):  # a bus with a wheel speed changes nothing for a method that ignores it
        assert a["mean"][m] == b["mean"][m]
    assert a["mean"]["kf-nhc-odo"]["rms"] < 0.5 * a["mean"]["kf-nhc"]["rms"]
    assert a["mean"]["kf-nhc-odo"]["max"] < 6.0


def test_the_scale_factor_is_learned_within_two_minutes_of_driving(captures) -> None:
    path, _ = captures
    frames, _, config = load(path)
    with Capture(path) as c:
        true_k = c.metadata["odometer"]["scale_factor"]
    nav = Navigator("kf-nhc-odo", config)
    aid = nav.parts.corrector.odometer
    moving = None
    for f in frames:
        nav.step(f)
        if moving is None and aid.last is not None and aid.last[1] > 3.0:
            moving = f.t
        if moving is not None and f.t >= moving + 120.0:
            break
    assert aid.estimator.ready
    assert abs(aid.estimator.scale_factor - true_k) < 0.003  # 0.3 % of the speed
    assert aid.accepted["kf1"] > 500 and aid.rejected["kf1"] < 0.01 * aid.accepted["kf1"]


def test_a_wheel_that_spins_or_a_signal_that_stops_is_rejected_and_navigation_goes_on(captures) -> None:
    path, _ = captures
    frames, truth, config = load(path)
    spin = (320.0, 324.0)  # inside the outage at 300 s: a wheel on ice reads 40 % fast
    lost = (330.0, 340.0)  # then the signal stops

    def faulty(f):
        if type(f) is MessageFrame and f.kind == "CCVS1":
            if spin[0] <= f.t < spin[1]:
                return MessageFrame(f.device, f.kind, f.t, {"wheel_speed": f.fields["wheel_speed"] * 1.4})
            if lost[0] <= f.t < lost[1]:
                return None
        return f

    bad = [g for g in map(faulty, frames) if g is not None]
    clean = outages.evaluate(frames, truth, [300.0], ["kf-nhc-odo"], 45.0, config)
    broken = outages.evaluate(bad, truth, [300.0], ["kf-nhc-odo"], 45.0, config)
    assert broken["mean"]["kf-nhc-odo"]["rms"] < clean["mean"]["kf-nhc-odo"]["rms"] + 1.0
    nav = Navigator("kf-nhc-odo", config)
    for f in outages.remove_gps(bad, [(300.0, 345.0)]):
        nav.step(f)
    aid = nav.parts.corrector.odometer
    assert aid.rejected["kf1"] >= 30  # the 40 fast readings, most of them
