"""``navhil simulate`` and ``navhil import``: captures whose raw channels are the devices' writes, whose
decoded channels are what the drivers make of them, with truth and metadata; bad input is one line."""

from pathlib import Path

import numpy as np
import pytest

from drivers.frames import GpsFrame, HeadingFrame, ImuFrame
from firmware_sim.streams import drive
from tools.capture.reader import Capture
from tools.cli import main

RTK = Path(__file__).parent / "data" / "rtklibexplorer-drive0708"


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    path = tmp_path_factory.mktemp("sim") / "suburban.mcap"
    assert main(["simulate", "suburban", "-o", str(path), "--seed", "2", "--duration", "20",
                 "--no-progress"]) == 0
    return path, drive("suburban", seed=2, duration=20)


def test_raw_channels_are_the_device_writes(simulated):
    path, d = simulated
    with Capture(path) as c:
        assert c.metadata["source"] == "simulate suburban seed 2" and c.metadata["seed"] == 2
        assert {n: v["baud"] for n, v in c.devices.items()} == {"imu440": 115200, "superstar2": 19200,
                                                                  "kvh": 4800}
        assert c.devices["imu440"]["settings"]["packet"] == "S1"
        for name, schedule in d.streams.items():
            got = list(c.raw(name))
            assert [b for _, b in got] == [b for _, b in schedule]
            np.testing.assert_allclose([t for t, _ in got], [t for t, _ in schedule], atol=1e-9)


def test_decoded_channels_are_the_raw_channels_decoded(simulated):
    path, _ = simulated
    with Capture(path) as c:
        frames = list(c.frames())
        imu = [f for f in frames if isinstance(f, ImuFrame)]
        stored = list(c.decoded("/imu"))
        assert len(stored) == len(imu) == 2001
        np.testing.assert_allclose([t for t, _ in stored], [f.t for f in imu], atol=1e-9)
        np.testing.assert_allclose([(m.accel.x, m.gyro.z) for _, m in stored],
                                   [(f.accel[0], f.gyro[2]) for f in imu])
        gps = [f for f in frames if isinstance(f, GpsFrame)]
        fixes = [f for f in gps if f.mode not in ("none", "init")]
        stored = list(c.decoded("/gps/fix"))  # the Map's channel carries fixes only
        no_fix = [m for _, m in c.decoded("/superstar2/messages") if m["type"] == "GpsFrame"]
        assert len(gps) == 21 and len(stored) == len(fixes) and len(no_fix) == len(gps) - len(fixes)
        np.testing.assert_allclose([m.latitude for _, m in stored], np.degrees([f.lat for f in fixes]))
        headings = [f for f in frames if isinstance(f, HeadingFrame)]
        stored = list(c.decoded("/compass/heading"))
        assert len(stored) == len(headings) == 201
        np.testing.assert_allclose([m.heading for _, m in stored], [f.heading for f in headings])
        for device in ("imu440", "superstar2", "kvh"):
            assert c.decoder_stats(device)["checksum_errors"] == 0


def test_truth_at_ten_hertz(simulated):
    path, d = simulated
    with Capture(path) as c:
        truth = c.solutions("truth")
    np.testing.assert_allclose(np.diff(truth["t"]), 0.1, atol=1e-9)
    np.testing.assert_allclose(truth["lat"], d.truth["lat"][::10], atol=1e-12)
    np.testing.assert_allclose(truth["heading"], d.truth["heading"][::10], atol=1e-9)


@pytest.mark.parametrize("argv, message", [
    (["simulate", "no-such-scenario"], "no scenario 'no-such-scenario'"),
    (["simulate", "suburban", "--duration", "-1"], "--duration: must be a number greater than 0"),
    (["import", "nonsense", "."], "unknown dataset 'nonsense'"),
    (["import", "wid", "/nonexistent/trial02"], "no CAR.csv"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys):
    out = tmp_path / "x.mcap"
    assert main([*argv, "-o", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_import_rtklibexplorer(tmp_path):
    out = tmp_path / "rtk.mcap"
    assert main(["import", "rtklibexplorer", str(RTK), "-o", str(out), "--seed", "1", "--no-progress"]) == 0
    with Capture(out) as c:
        assert c.metadata["source"] == "import rtklibexplorer" and "compass" in c.metadata["synthesised"]
        truth = c.solutions("truth")
        np.testing.assert_allclose(np.diff(truth["t"]), 0.25, atol=1e-6)  # the RTK solution's 4 Hz
        counts = {topic: n for topic, (_, n) in c.topics().items()}
        assert counts["/imu440/raw"] == counts["/imu"] > 54000
        assert counts["/superstar2/raw"] == counts["/gps/fix"]
        assert counts["/kvh/raw"] == counts["/compass/heading"]
