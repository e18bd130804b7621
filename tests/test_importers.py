"""Real drives imported as device streams: time alignment, axes and units, what is synthesised."""

import calendar
import math
from pathlib import Path

import numpy as np
import pytest

from drivers import registry
from drivers.frames import GpsFrame, ImuFrame
from firmware_sim.importers import rtklibexplorer, wid
from firmware_sim.importers.reference import DatasetError

RTK = Path(__file__).parent / "data" / "rtklibexplorer-drive0708"
WID = Path(__file__).parents[2] / "shared" / "data" / "wid-car"
G = 9.80665
DRIVE = rtklibexplorer.load(RTK, seed=1)


def decoded(drive, name):
    dec = registry.get(name).decoder(drive.devices[name]["baud"])
    frames = [f for t, data in drive.streams[name] for f in dec.feed(data, t)]
    assert dec.stats.checksum_errors == 0 and dec.stats.bytes_discarded == 0
    return frames


def test_rtk_imu_clock_from_the_tag_file():
    # README: the first IMU sample (second CSV line) at 19:34:21.878 GPST; the whole log 548.6 s
    first = DRIVE.metadata["gpst_start"]
    assert first - calendar.timegm((2025, 7, 8, 19, 34, 21)) == pytest.approx(0.878, abs=0.01)
    rows = np.loadtxt(RTK / "imu_1934.csv", delimiter=",")[1:-1]
    ticks = (rows[:, 6] - rows[0, 6]) / 1000.0
    imu_t = DRIVE.imu.t
    # the IMU clock runs at the tick's rate (the CRLF byte count: a 2 % error otherwise)
    assert (imu_t[-1] - imu_t[0]) / ticks[len(imu_t) - 1] == pytest.approx(1.0, abs=2e-4)
    # UTC = GPST - 18 s; the GPS fix at t carries that UTC
    fixes = [f for f in decoded(DRIVE, "superstar2") if isinstance(f, GpsFrame)]
    assert fixes[0].utc == pytest.approx(first - 18.0, abs=1e-6)


def test_rtk_imu_in_imu440_axes_and_units():
    frames = decoded(DRIVE, "imu440")
    assert len(frames) == len(DRIVE.imu.t) and all(isinstance(f, ImuFrame) and f.kind == "S1" for f in frames)
    # at rest the raw IMU reads (+0.118, +0.031, +1.005) g with x back, z up: IMU-440 x forward, z down
    rest = np.array([f.accel for f in frames[:200]]).mean(axis=0) / G
    np.testing.assert_allclose(rest, [-0.118, 0.031, -1.005], atol=0.01)
    raw = np.loadtxt(RTK / "imu_1934.csv", delimiter=",", max_rows=201)[1:]
    np.testing.assert_allclose([f.gyro for f in frames[:200]], np.radians(raw[:, 3:6]) * [-1, 1, -1],
                               atol=7 * math.pi / 2**16 / 2 + 1e-12)
    # z down: a right turn (heading increasing) is a positive z rate, at the course rate
    truth = DRIVE.truth
    moving = np.hypot(truth["vel_enu"][:, 0], truth["vel_enu"][:, 1]) > 3.0
    course_rate = np.gradient(np.unwrap(truth["heading"]), truth["t"])
    yaw_rate = np.interp(truth["t"], DRIVE.imu.t, DRIVE.imu.gyro[:, 2])
    assert np.polyfit(course_rate[moving], yaw_rate[moving], 1)[0] == pytest.approx(1.0, abs=0.05)


def test_rtk_synthesised_gps_and_compass_follow_the_reference():
    truth = DRIVE.truth
    gps = [f for f in decoded(DRIVE, "superstar2") if isinstance(f, GpsFrame)]
    t = np.array([f.t for f in gps]) - 0.06  # the receiver sends its fix 60 ms after the epoch
    np.testing.assert_allclose(np.diff(t), 1.0, atol=1e-9)
    assert {f.mode for f in gps} == {"3d"}
    north = (np.array([f.lat for f in gps]) - np.interp(t, truth["t"], truth["lat"])) * 6.37e6
    assert 1.0 < north.std() < 6.0  # Superstar II grade, 3 m per axis
    heading = decoded(DRIVE, "kvh")
    assert len(heading) == len(DRIVE.compass.t)
    moving = np.interp(DRIVE.compass.t, truth["t"], np.hypot(*truth["vel_enu"][:, :2].T)) > 3.0
    ref = np.interp(DRIVE.compass.t, truth["t"], np.unwrap(truth["heading"]))
    err = np.angle(np.exp(1j * (np.array([f.heading for f in heading]) - ref)))[moving]
    assert np.degrees(np.abs(err)).max() < 10.0 and 0.1 < np.degrees(err.std()) < 2.0


def test_rtk_metadata_says_what_is_synthesised():
    m = DRIVE.metadata
    assert m["source"] == "import rtklibexplorer" and "BSD-3" in m["dataset"]
    for what in ("GPS", "compass", "temperatures", "roll and pitch"):
        assert what in m["synthesised"]
    assert np.isnan(DRIVE.truth["roll"]).all() and DRIVE.trajectory is None


def test_missing_files_are_one_clear_error(tmp_path):
    with pytest.raises(DatasetError, match=r"no imu_1934\.csv"):
        rtklibexplorer.load(tmp_path)
    with pytest.raises(DatasetError, match=r"no CAR\.csv"):
        wid.load(tmp_path)
    (tmp_path / "CAR.csv").write_text("sep=,\nPacketCounter\nnot,numbers\n")
    (tmp_path / "GNSS.csv").write_text("Timestamp\n1,2\n")
    with pytest.raises(DatasetError):
        wid.load(tmp_path)


@pytest.mark.skipif(not WID.is_dir(), reason="WID data only in ../shared/data")
def test_wid_trial_alignment_axes_and_streams():
    drive = wid.load(WID / "trial02", seed=2)
    m = drive.metadata
    assert m["car_lag_s"] == pytest.approx(0.25, abs=0.05)  # README: CAR leads GNSS by 0.25 s in trial 02
    assert min(m["mount_fit_r"]) > 0.7 and "warning" not in m
    frames = decoded(drive, "imu440")
    assert len(frames) == len(drive.imu.t)
    # levelled: at rest gravity on -z only; 120 Hz kept
    rest = np.array([f.accel for f in frames[:120]]).mean(axis=0)
    np.testing.assert_allclose(rest, [0.0, 0.0, -9.68], atol=0.1)
    assert m["imu_rate_hz"] == pytest.approx(120.0, rel=1e-3)
    # a right turn is a positive z rate, at the reference's course rate
    truth = drive.truth
    moving = np.hypot(truth["vel_enu"][:, 0], truth["vel_enu"][:, 1]) > 2.0
    course_rate = np.gradient(np.unwrap(truth["heading"]), truth["t"])
    yaw_rate = np.interp(truth["t"], drive.imu.t, drive.imu.gyro[:, 2])
    assert np.corrcoef(course_rate[moving], yaw_rate[moving])[0, 1] > 0.8
    assert [f.kind for f in decoded(drive, "kvh")[:3]] == ["HDM"] * 3
    assert len(decoded(drive, "superstar2")) == len(drive.gps.t)


@pytest.mark.skipif(not WID.is_dir(), reason="WID data only in ../shared/data")
def test_wid_poor_mount_fit_is_flagged():
    drive = wid.load(WID / "trial06", seed=2)
    assert "warning" in drive.metadata and drive.metadata["car_lag_s"] == pytest.approx(0.4, abs=0.05)
