"""A drive as byte streams: the drivers decode it without a checksum failure and give back the simulated
values to the packet's resolution; same seed, same bytes; rates and line margins as documented."""

import math

import numpy as np
import pytest

from drivers import registry
from drivers.frames import GpsFrame, HeadingFrame, ImuFrame
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive, line_use

# A tunnel 150-250 m along: after the first fix (45 s), the car is in it from about 64 s to 72 s.
SCENARIO = scenario_from_dict({
    "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0, "declination": -5.0},
    "segments": [{"kind": "standstill", "duration": 50}, {"kind": "accelerate", "speed": 15.0},
                 {"kind": "cruise", "duration": 30}],
    "zones": [{"kind": "tunnel", "start": 150, "length": 100}]})
DRIVE = drive(SCENARIO, seed=11)


def decoded(name):
    dec = registry.get(name).decoder(DRIVE.devices[name]["baud"])
    frames = [f for t, data in DRIVE.streams[name] for f in dec.feed(data, t)] + dec.finish()
    return frames, dec.stats


@pytest.mark.parametrize("name", ["imu440", "superstar2", "kvh"])
def test_every_write_decodes_to_one_frame_at_its_time(name):
    frames, stats = decoded(name)
    assert stats.checksum_errors == 0 and stats.bytes_discarded == 0 and stats.counters == {}
    assert [f.t for f in frames] == [t for t, _ in DRIVE.streams[name]]


def test_imu_values_within_s1_resolution():
    frames, _ = decoded("imu440")
    imu = DRIVE.imu
    assert all(isinstance(f, ImuFrame) and f.kind == "S1" for f in frames) and len(frames) == len(imu.t)
    res_a, res_w = 20 / 2**16 * 9.80665, 7 * math.pi / 2**16
    np.testing.assert_allclose([f.accel for f in frames], imu.accel, atol=res_a / 2)
    np.testing.assert_allclose([f.gyro for f in frames], imu.gyro, atol=res_w / 2)
    np.testing.assert_allclose([f.temperature for f in frames], imu.temperature, atol=200 / 2**16 / 2)
    assert [f.seq for f in frames] == list(range(len(frames)))


def test_gps_values_and_the_tunnel_outage():
    frames, _ = decoded("superstar2")
    gps = DRIVE.gps
    assert all(isinstance(f, GpsFrame) and f.kind == "ss2-20" for f in frames) and len(frames) == len(gps.t)
    np.testing.assert_allclose([f.utc - SCENARIO.start.utc for f in frames], gps.t)
    ok = gps.valid
    assert 0 < ok.sum() < len(ok) - 45  # the tunnel took some epochs after the first fix
    got = [f for f, v in zip(frames, ok, strict=True) if v]
    np.testing.assert_array_equal([(f.lat, f.lon) for f in got], np.c_[gps.lat[ok], gps.lon[ok]])
    np.testing.assert_allclose([f.height for f in got], gps.height[ok], rtol=1e-7)  # float32 on the wire
    np.testing.assert_allclose([f.vel_enu for f in got], gps.vel_enu[ok], atol=1e-5)
    assert {f.mode for f in got} == {"3d"} and {f.extra["op_mode"] for f in got} == {3}
    lost = [f for f, v in zip(frames, ok, strict=True) if not v]
    assert {f.mode for f in lost} == {"init", "none"} and {f.sats for f in lost} == {0}
    assert {f.extra["op_mode"] for f in lost} == {0} and {f.hfom for f in lost} == {9999.0}
    # before the first fix the stored position (the start), after losing it the last fix
    assert (lost[0].lat, lost[0].lon) == (DRIVE.truth["lat"][0], DRIVE.truth["lon"][0])
    last = np.flatnonzero(ok)[np.flatnonzero(ok) < np.flatnonzero(~ok & (gps.t > 45))[0]][-1]
    tunnel = [f for f, v, t in zip(frames, ok, gps.t, strict=True) if not v and t > 45]
    assert {(f.lat, f.lon) for f in tunnel} == {(gps.lat[last], gps.lon[last])}
    in_tunnel = [t for t0, t1 in DRIVE.metadata["gps_outages"] if t0 > 45 for t in (t0, t1)]
    assert len(in_tunnel) == 2 and 60 < in_tunnel[0] < in_tunnel[1] < 80


def test_compass_values_within_a_tenth_of_a_degree():
    frames, _ = decoded("kvh")
    assert all(isinstance(f, HeadingFrame) and f.kind == "HDM" and not f.true for f in frames)
    diff = np.angle(np.exp(1j * (np.array([f.heading for f in frames]) - DRIVE.compass.heading)))
    assert np.abs(diff).max() <= math.radians(0.05) + 1e-9


def test_same_seed_same_bytes_other_seed_other_bytes():
    again = drive(SCENARIO, seed=11)
    other = drive(SCENARIO, seed=12)
    for name in DRIVE.streams:
        assert again.streams[name] == DRIVE.streams[name]
        assert other.streams[name] != again.streams[name]
    short = drive(SCENARIO, seed=11, duration=20.0)
    assert short.streams["imu440"][-1][0] == 20.0 and len(short.streams["superstar2"]) == 21


def test_rates_and_line_margins():
    period = {"imu440": 0.01, "superstar2": 1.0, "kvh": 0.1}
    busy = {"imu440": 0.269, "superstar2": 0.0401, "kvh": 0.396}
    for name, schedule in DRIVE.streams.items():
        t = np.array([s[0] for s in schedule])
        np.testing.assert_allclose(np.diff(t), period[name], atol=1e-9)
        use = DRIVE.metadata["line"][name]
        assert use == line_use(schedule, DRIVE.devices[name]["baud"])
        assert use["worst"] == pytest.approx(busy[name], abs=1e-3) and use["worst"] < 0.5
    assert {n: d["baud"] for n, d in DRIVE.devices.items()} == {n: registry.get(n).baud for n in period}


def test_truth_and_metadata():
    truth = DRIVE.truth
    assert len(truth) == len(DRIVE.trajectory.t) and truth["t"][-1] == DRIVE.metadata["duration"]
    np.testing.assert_allclose(truth["heading"][0], math.radians(45.0))
    zone = DRIVE.metadata["zones"][0]
    assert zone["kind"] == "tunnel" and 60 < zone["t"][0] < zone["t"][1] < 75
    assert DRIVE.metadata["source"] == "simulate scenario seed 11"
