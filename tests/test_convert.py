"""navhil convert: raw device dumps (times rebuilt from the devices' own tags and the baud), timestamp,hex
dumps, CAN logs and captures into one capture, the raw channels byte for byte; bad inputs refused in one
line with nothing left behind."""

from __future__ import annotations

import calendar
import math
import shutil
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from drivers import imu440, kvh, superstar2
from drivers.frames import GpsFrame, HeadingFrame, ImuFrame, SolutionFrame
from drivers.j1939.codec import imu_messages
from tools.capture.convert import convert
from tools.capture.dumps.classify import classify
from tools.capture.dumps.raw import Retimer
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter
from tools.cli import main

UTC0 = calendar.timegm((2026, 6, 1, 8, 0, 0))


def imu_packet(k: int, seq: int | None = None) -> bytes:
    return imu440.encode(ImuFrame("imu440", "S1", None, (0.01 * (k % 100), 0.2, -9.8),
                                  (0.01, 0.002 * (k % 50), 0.03), temperature=25.0,
                                  rate_temperature=(25.0, 25.0, 25.0),
                                  seq=(k if seq is None else seq) & 0xFFFF))


def gps_message(k: int) -> bytes:
    return superstar2.encode(GpsFrame("superstar2", "ss2-20", None, lat=0.5 + 1e-7 * k, lon=-1.5, height=10.0,
                                      vel_enu=(1.0, 2.0, 0.0), speed=2.25, track=0.4, hfom=3.0, vfom=5.0,
                                      hdop=1.2, vdop=2.0, sats=9, mode="3d", utc=UTC0 + k))


def heading_sentence(k: int) -> bytes:
    return kvh.encode(HeadingFrame("kvh", "HDM", None, (0.01 * k) % (2 * math.pi)))


def make_dumps(d: Path, seconds: int = 10) -> dict[str, Path]:
    """Raw dumps (no times) of the rig's three devices: S1 at 100 Hz, #20 at 1 Hz, HDM at 10 Hz."""
    d.mkdir(parents=True, exist_ok=True)
    paths = {"imu440": d / "imu.bin", "superstar2": d / "gps.bin", "kvh": d / "kvh.bin"}
    paths["imu440"].write_bytes(b"".join(imu_packet(k) for k in range(seconds * 100)))
    paths["superstar2"].write_bytes(b"".join(gps_message(k) for k in range(seconds)))
    paths["kvh"].write_bytes(b"".join(heading_sentence(k) for k in range(seconds * 10)))
    return paths


def _raw_bytes(path: Path, device: str) -> bytes:
    with Capture(path) as c:
        return b"".join(d for _, d in c.raw(device))


def test_three_raw_dumps_into_one_capture_byte_exact_with_rebuilt_times(tmp_path: Path) -> None:
    dumps = make_dumps(tmp_path / "in")
    out = tmp_path / "out.mcap"
    summary = convert(list(dumps.values()), out)
    assert [s["device"] for s in summary["inputs"]] == ["imu440", "superstar2", "kvh"]
    assert all(s["chosen"].startswith("guessed from content") for s in summary["inputs"])
    with Capture(out) as c:
        for device, path in dumps.items():
            assert b"".join(d for _, d in c.raw(device)) == path.read_bytes()
        assert c.origin_ns == UTC0 * 10**9  # the first GPS byte at t = 0: the receiver's UTC
        frames = list(c.frames())
        imu = [f for f in frames if isinstance(f, ImuFrame)]
        np.testing.assert_allclose([f.t for f in imu], np.arange(1000) / 100, atol=1e-9)  # the counter
        gps = [f for f in frames if isinstance(f, GpsFrame)]
        np.testing.assert_allclose([f.t for f in gps], np.arange(10.0), atol=1e-9)  # UTC of each fix
        hdg = [f for f in frames if isinstance(f, HeadingFrame)]
        np.testing.assert_allclose([f.t for f in hdg], np.arange(100) / 10, atol=1e-9)  # the rig's =r rate
        dev = c.devices
        assert "counter" in dev["imu440"]["time"] and "UTC" in dev["superstar2"]["time"]
        assert "one heading every 0.1 s" in dev["kvh"]["time"]
        assert dev["kvh"]["baud"] == 4800 and c.metadata["source"].startswith("convert imu.bin")
        assert {t for t, _ in c.topics().items()} >= {"/imu", "/gps/fix", "/compass/heading", "/diagnostics"}


def test_every_schema_decodes_with_the_mcap_readers_and_crcs(tmp_path: Path) -> None:
    dumps = make_dumps(tmp_path / "in", 3)
    src = tmp_path / "sim.mcap"
    with CaptureWriter(src, {"devices": {}, "source": "test"}, origin_ns=UTC0 * 10**9) as w:
        for k in range(30):
            w.frame(SolutionFrame("truth", "truth", k / 10, 0.5 + 1e-8 * k, -1.5, 10.0, (1.0, 0.0, 0.0), 0.0,
                                  0.01, 0.3))
    out = tmp_path / "out.mcap"
    convert([*dumps.values(), src], out)
    with open(out, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        schemas = {ch.topic: summary.schemas[ch.schema_id].name
                   for ch in summary.channels.values() if ch.schema_id}
        counts: dict[str, int] = {}
        for _, channel, _, msg in reader.iter_decoded_messages(topics=list(schemas)):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert msg is not None
    assert schemas["/gps/fix"] == "foxglove.LocationFix" and schemas["/truth/fix"] == "foxglove.LocationFix"
    assert schemas["/truth/pose"] == "foxglove.PoseInFrame"
    assert schemas["/truth/tf"] == "foxglove.FrameTransform"
    assert schemas["/diagnostics"] == "foxglove.Log"
    assert schemas["/imu"] == "navhil.Imu" and schemas["/compass/heading"] == "navhil.Heading"
    assert counts["/imu"] == 300 and counts["/truth/tf"] == 30 and counts["/gps/fix"] == 3


def test_a_capture_converts_back_to_the_same_raw_bytes_and_times(tmp_path: Path) -> None:
    dumps = make_dumps(tmp_path / "in", 5)
    first = tmp_path / "first.mcap"
    convert(list(dumps.values()), first)
    again = tmp_path / "again.mcap"
    summary = convert([first], again)
    assert summary["inputs"][0]["format"] == "capture"
    with Capture(first) as a, Capture(again) as b:
        assert a.raw_devices() == b.raw_devices() == ["imu440", "kvh", "superstar2"]
        for device in a.raw_devices():
            assert list(a.raw(device)) == list(b.raw(device))
        assert b.devices["imu440"]["time"] == a.devices["imu440"]["time"]
        assert b.topics()["/imu"] == a.topics()["/imu"]


def test_timestamp_hex_text_dump(tmp_path: Path) -> None:
    stream = b"".join(imu_packet(k) for k in range(50))
    reads = [(UTC0 + 0.5 + i * 0.004, stream[i * 37:(i + 1) * 37])
             for i in range(math.ceil(len(stream) / 37))]
    text = tmp_path / "imu.txt"
    text.write_text("timestamp,hex\n" + "".join(f"{t:.6f},{d.hex()}\n" for t, d in reads))
    out = tmp_path / "out.mcap"
    summary = convert([text], out)
    assert summary["inputs"][0]["device"] == "imu440" and summary["inputs"][0]["frames"] == 50
    with Capture(out) as c:
        got = list(c.raw("imu440"))
        assert b"".join(d for _, d in got) == stream
        np.testing.assert_allclose([t for t, _ in got], [t - UTC0 for t, _ in reads], atol=1e-6)
        assert c.origin_ns == UTC0 * 10**9


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_can_logs_by_python_can(tmp_path: Path, suffix: str) -> None:
    log = tmp_path / f"bus{suffix}"
    sent = []
    with can.Logger(str(log)) as logger:
        for k in range(20):
            f = ImuFrame("j1939:0x80", "j1939", None, (0.1, 0.2, 9.8), (0.01 * k, 0.0, -0.02))
            for i, msg in enumerate(imu_messages(f, 0x80)):
                msg.timestamp = UTC0 + k * 0.01 + i * 0.0005
                msg.channel = 0
                logger(msg)
                sent.append(msg)
    out = tmp_path / "out.mcap"
    summary = convert([log], out)
    assert summary["inputs"][0]["format"] == "CAN log" and summary["inputs"][0]["frames"] == 20
    with Capture(out) as c:
        raw = [d.decode() for _, d in c.raw("can")]
        assert raw == [f"{m.arbitration_id:08X}#{m.data.hex().upper()}" for m in sent]
        imu = [f for f in c.frames() if isinstance(f, ImuFrame)]
        assert len(imu) == 20 and imu[3].gyro[0] == pytest.approx(0.03, abs=1e-3)


def test_counter_wrap_and_reset_keep_the_time_going_forward(tmp_path: Path) -> None:
    seqs = list(range(65500, 65536)) + list(range(0, 40)) + list(range(0, 30))  # a wrap, then a restart
    dump = tmp_path / "imu.bin"
    dump.write_bytes(b"".join(imu_packet(k, s) for k, s in enumerate(seqs)))
    out = tmp_path / "out.mcap"
    summary = convert([], out, [("imu440", dump)])
    assert summary["inputs"][0]["chosen"] == "named"
    assert summary["inputs"][0]["time"]["counter_resets"] == 1
    with Capture(out) as c:
        t = np.array([f.t for f in c.frames()])
    np.testing.assert_allclose(t[:76], np.arange(76) / 100, atol=1e-9)  # across the wrap: the counter
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(np.diff(t[76:]), 0.01, atol=1e-9)  # the restarted counter


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["imu", "junk"]), st.binary(max_size=40)), max_size=30),
       st.integers(1, 4000))
def test_property_retimer_keeps_every_byte_in_order(parts: list[tuple[str, bytes]], cut: int) -> None:
    stream = b"".join(imu_packet(k) if kind == "imu" else junk for k, (kind, junk) in enumerate(parts))
    r = Retimer("imu440", 115200)
    messages = r.feed(stream[:cut]) + r.feed(stream[cut:]) + r.finish()
    assert b"".join(d for _, d, _ in messages) == stream
    times = [t for t, _, _ in messages]
    assert times == sorted(times)
    assert sum(len(f) for _, _, f in messages) == r.stats["frames"]


def _one_line_error(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    assert main(["convert", "--no-progress", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("navhil convert: ")
    return err


def test_bad_inputs_one_line_and_nothing_left_behind(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    dumps = make_dumps(tmp_path / "in", 2)
    out = tmp_path / "out" / "o.mcap"
    out.parent.mkdir()
    noise = tmp_path / "noise.dat"
    noise.write_bytes(np.random.default_rng(1).bytes(5000).replace(b"U", b"u").replace(b"$", b"#"))
    assert "unknown format" in _one_line_error(capsys, str(noise), "-o", str(out))
    err = _one_line_error(capsys, str(dumps["imu440"]), "--device", f"kvh={dumps['superstar2']}",
                          "-o", str(out))
    assert "nothing decodes as kvh" in err
    second = tmp_path / "kvh-again.bin"
    shutil.copy(dumps["kvh"], second)
    assert "one input per device" in _one_line_error(capsys, str(dumps["kvh"]), str(second), "-o", str(out))
    assert "cannot read" in _one_line_error(capsys, str(tmp_path / "missing.bin"), "-o", str(out))
    assert "unknown device" in _one_line_error(capsys, "--device", f"gyro={dumps['kvh']}", "-o", str(out))
    assert list(out.parent.iterdir()) == []


def test_a_truncated_capture_is_said_and_read_up_to_its_end(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    dumps = make_dumps(tmp_path / "in", 5)
    whole = tmp_path / "whole.mcap"
    convert(list(dumps.values()), whole)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size * 2 // 3])
    out = tmp_path / "out.mcap"
    assert main(["convert", "--no-progress", str(cut), "-o", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("navhil convert: warning:") and "truncated" in err[-1]
    with Capture(out) as c:
        assert c.complete
        kept = _raw_bytes(out, "imu440")
        assert dumps["imu440"].read_bytes().startswith(kept) and len(kept) > 0


def test_the_device_of_a_dump_is_guessed_from_its_content(tmp_path: Path) -> None:
    dumps = make_dumps(tmp_path / "in", 2)
    for device, path in dumps.items():
        moved = tmp_path / f"mystery-{device}"
        shutil.copy(path, moved)
        assert classify(moved).device == device
    as_log = tmp_path / "compass.log"  # a .log that is not candump's is read by its content
    shutil.copy(dumps["kvh"], as_log)
    assert (classify(as_log).kind, classify(as_log).device) == ("raw", "kvh")


def test_kvh_at_its_configured_rate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dumps = make_dumps(tmp_path / "in", 3)
    out = tmp_path / "out.mcap"
    assert main(["convert", "--no-progress", str(dumps["kvh"]), "--rate", "kvh=10", "-o", str(out)]) == 0
    assert capsys.readouterr().err.startswith(f"wrote {out}: kvh.bin (raw dump, kvh, guessed from content")
    with Capture(out) as c:
        np.testing.assert_allclose([f.t for f in c.frames()], np.arange(30) / 10, atol=1e-9)
        assert "one heading every 0.1 s" in c.devices["kvh"]["time"]
        assert b"".join(d for _, d in c.raw("kvh")) == dumps["kvh"].read_bytes()
    assert "superstar2" in _one_line_error(capsys, str(dumps["superstar2"]), "--rate", "superstar2=1",
                                           "-o", str(out))
    assert "not a positive number" in _one_line_error(capsys, str(dumps["kvh"]), "--rate", "kvh=0",
                                                      "-o", str(out))
