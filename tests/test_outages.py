"""Outage evaluation: GPS removal, automatic outage placement, and the metrics on cases with known answers."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from drivers.frames import SOLUTION_DTYPE, GpsFrame, HeadingFrame, ImuFrame
from fusion import earth
from fusion.kf import Kf
from fusion.methods import register, unregister
from fusion.navigator import MethodParts, run
from fusion.outages import (
    alignment_time,
    auto_outages,
    evaluate,
    gps_fix_times,
    horizontal_error,
    remove_gps,
)
from tests.test_navigator import simulate


def test_remove_gps_turns_fixes_inside_the_windows_into_no_fix_frames():
    frames = []
    for t in range(10):
        frames.append(ImuFrame("imu", "S1", float(t), (0.0, 0.0, -9.8), (0.0, 0.0, 0.0)))
        frames.append(GpsFrame("gps", "fix", float(t), 0.5, 2.0, 10.0, (1.0, 0.0, 0.0), mode="3d"))
        frames.append(HeadingFrame("kvh", "HDM", float(t), 1.0))
    frames.append(GpsFrame("gps", "fix", 10.0, mode="none"))  # an outage the recording already had
    out = list(remove_gps(frames, [(2.0, 4.0), (7.5, 8.5)]))
    assert len(out) == len(frames)
    fixed = [f.t for f in out if type(f) is GpsFrame and f.mode == "3d"]
    assert fixed == [0.0, 1.0, 4.0, 5.0, 6.0, 7.0, 9.0]
    assert all(f.lat is None for f in out if type(f) is GpsFrame and f.mode == "none")
    assert [f for f in out if type(f) is not GpsFrame] == [f for f in frames if type(f) is not GpsFrame]
    assert_allclose(gps_fix_times(out), fixed)


def test_auto_outages_leave_gps_before_each_and_spread_over_the_drive():
    valid = np.concatenate([np.arange(45.0, 700.0), np.arange(760.0, 1500.0)])  # a real outage 700-760
    starts = auto_outages(1500.0, valid, length=45.0, n=6)
    assert len(starts) == 6
    lead = 2 * 45.0 + 5.0
    for a in starts:
        assert a >= 120.0 and a + 45.0 <= 1500.0
        before = valid[(valid >= a - lead) & (valid <= a)]
        assert before[0] <= a - lead + 1.0 and np.diff(before).max() <= 1.5  # GPS all through the lead
    assert np.all(np.diff(starts) >= 45.0 + lead)  # one outage's lead is never inside the one before
    assert starts[-1] - starts[0] > 1000.0  # spread, not bunched at the start
    assert not any(a < 760.0 + lead and a + 45 > 700.0 for a in starts)  # clear of the real outage
    assert auto_outages(180.0, valid, n=8) == []  # too short for one after its lead


def test_horizontal_error_against_interpolated_truth():
    truth = np.zeros(3, SOLUTION_DTYPE)
    truth["t"] = [0.0, 1.0, 2.0]
    truth["lat"] = [0.5, 0.5 + 1e-6, 0.5 + 2e-6]
    truth["lon"] = 2.0
    sol = np.zeros(2, SOLUTION_DTYPE)
    sol["t"] = [0.5, 1.5]
    rm, rn = earth.radii(0.5)
    east, north = 3.0 / (rn * math.cos(0.5)), 4.0 / rm
    sol["lat"] = [0.5 + 0.5e-6 + north, 0.5 + 1.5e-6 + north]
    sol["lon"] = 2.0 + east
    assert_allclose(horizontal_error(sol, truth), 5.0, rtol=1e-6)  # 3 m east, 4 m north of the truth


@pytest.fixture(scope="module")
def drive():
    return simulate(seconds=400.0)


def test_evaluate_reports_known_errors_per_outage_and_their_mean(drive):
    # a method whose output is the truth plus an error growing at 1 m/s east from each outage's start:
    # max = the outage length, RMS = length / sqrt(3) (20 Hz samples of a ramp)
    starts = [150.0, 300.0]
    ta = drive.truth_array

    def ramp(view):
        since = min((view.t - s for s in starts if s <= view.t <= s + 30.0), default=0.0)
        i = round(view.t * 100.0)  # solution times are truth sample times
        lat = ta["lat"][i]
        rn = earth.radii(lat)[1]
        return lat, ta["lon"][i] + since / (rn * math.cos(lat)), 0.0

    register("ramp", lambda config: MethodParts(Kf, corrector=ramp))
    try:
        res = evaluate(drive.frames, ta, starts, ("ramp", "kf"), length=30.0, config=drive.config)
    finally:
        unregister("ramp")
    assert [o["start"] for o in res["outages"]] == starts
    assert all(o["length"] == 30.0 for o in res["outages"])
    for o in res["outages"]:
        assert o["methods"]["ramp"]["max"] == pytest.approx(30.0, abs=1e-3)
        assert o["methods"]["ramp"]["rms"] == pytest.approx(30.0 / math.sqrt(3), rel=0.01)
        assert 2.0 < o["methods"]["kf"]["rms"] < o["methods"]["kf"]["max"] < 200.0  # the INS drifts
    for m in ("ramp", "kf"):
        for k in ("max", "rms"):
            assert res["mean"][m][k] == pytest.approx(np.mean([o["methods"][m][k] for o in res["outages"]]))


def test_errors_grow_inside_an_outage_only(drive):
    res = evaluate(drive.frames, drive.truth_array, [250.0], ("kf",), length=45.0, config=drive.config)
    sol = run("kf", drive.frames, drive.config)
    inside = (sol["t"] >= 250.0) & (sol["t"] <= 295.0)
    with_gps = horizontal_error(sol[inside], drive.truth_array).max()
    assert with_gps < 10.0
    assert res["outages"][0]["methods"]["kf"]["max"] > 3 * with_gps


def test_real_outages_are_the_gaps_with_gps_before_them_stretched_to_the_length() -> None:
    from fusion.outages import real_outages

    fixes = np.concatenate([np.arange(0, 200), np.arange(210, 300), np.arange(400, 500), np.arange(502, 700)])
    # 200-210: 95 s of GPS before it (0..199): kept, stretched to 45 s; 300-400: only 89 s of GPS since 210:
    # skipped; 500-502: 100 s since 400, and after 210 + 45: kept
    assert real_outages(fixes, 45.0) == [(199.0, 45.0), (499.0, 45.0)]
    assert real_outages(fixes, 5.0, lead=50.0) == [(199.0, 11.0), (299.0, 101.0), (499.0, 5.0)]


def test_alignment_time_is_where_the_solutions_begin(drive):
    # the simulated receiver's first fix comes at 45 s; the navigator aligns on it, not before
    aligned = alignment_time(drive.frames, drive.config)
    first_fix = gps_fix_times(drive.frames)[0]
    sol = run("kf", drive.frames, drive.config)
    assert first_fix <= aligned < first_fix + 1.0
    assert aligned <= sol["t"][0] < aligned + 0.1
    # without GPS it never aligns, and no method has a solution
    no_gps = list(remove_gps(drive.frames, [(0.0, 1e9)]))
    assert alignment_time(no_gps, drive.config) is None and len(run("kf", no_gps, drive.config)) == 0
