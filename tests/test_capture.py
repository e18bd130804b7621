"""Captures: what goes in comes back out, bytes exact; schemas decode with the mcap readers; a capture cut
short keeps what was flushed and recovers into a complete file."""

from __future__ import annotations

import calendar
import math
import shutil
from pathlib import Path

import can
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from drivers import imu440, kvh, superstar2
from drivers.frames import GpsFrame, HeadingFrame, ImuFrame, MessageFrame, SolutionFrame
from tools.capture import CaptureError
from tools.capture.reader import Capture
from tools.capture.recover import recover
from tools.capture.writer import CaptureWriter

ORIGIN = calendar.timegm((2026, 6, 1, 8, 0, 0)) * 10**9


def _imu(i: int) -> bytes:
    return imu440.encode(ImuFrame("imu440", "S1", None, (0.1 * i, 0.2, -9.8), (0.01, 0.02 * i, 0.03),
                                  temperature=25.0, rate_temperature=(25.0, 25.0, 25.0), seq=i))


def _gps(i: int) -> bytes:
    return superstar2.encode(GpsFrame("superstar2", "ss2-20", None, lat=0.5 + 1e-6 * i, lon=-1.5, height=10.0,
                                      vel_enu=(1.0, 2.0, 0.0), speed=2.25, track=0.4, hfom=3.0, vfom=5.0,
                                      hdop=1.2, vdop=2.0, sats=9, mode="3d",
                                      utc=calendar.timegm((2026, 6, 1, 8, 0, i))))


def _truth(t: float) -> SolutionFrame:
    return SolutionFrame("truth", "truth", t, 0.5 + 1e-7 * t, -1.5, 12.0, (1.0, 2.0, 0.1), 0.01 * t, -0.02,
                         (0.3 * t) % (2 * math.pi))


def _same_reads(got: list[tuple[float, bytes]], want: list[tuple[float, bytes]]) -> None:
    """Bytes exact; times to the nanosecond MCAP keeps."""
    assert [d for _, d in got] == [d for _, d in want]
    np.testing.assert_allclose([t for t, _ in got], [t for t, _ in want], rtol=0, atol=1e-9)


def _write(path: Path, seconds: int = 3, close: bool = True, recoverable: bool = False, tap: object = None
           ) -> tuple[CaptureWriter, dict]:
    sent: dict[str, list[tuple[float, bytes]]] = {"imu440": [], "superstar2": [], "kvh": []}
    w = CaptureWriter(path, {"devices": {"imu440": {"baud": 115200}, "superstar2": {"baud": 19200},
                                         "kvh": {"baud": 4800}}, "source": "test"}, origin_ns=ORIGIN,
                      recoverable=recoverable, tap=tap)  # type: ignore[arg-type]
    for k in range(seconds * 100):
        t = k / 100
        packet = _imu(k)
        w.raw("imu440", t, packet[:10])  # a read can end anywhere in a packet
        w.raw("imu440", t + 10 * 10 / 115200, packet[10:])
        sent["imu440"].append((t, packet))
        if k % 10 == 0:
            line = kvh.encode(HeadingFrame("kvh", "HDM", None, 0.01 * k))
            w.raw("kvh", t + 0.003, line)
            sent["kvh"].append((t + 0.003, line))
            w.frame(_truth(t))
        if k % 100 == 0:
            data = _gps(k // 100)
            w.raw("superstar2", t + 0.005, data)
            sent["superstar2"].append((t + 0.005, data))
    w.log(0.5, "warning", "test warning")
    w.can(1.0, can.Message(arbitration_id=0x18F02A80, data=bytes(range(8)), is_extended_id=True))
    if close:
        w.close()
    return w, sent


def test_raw_channels_come_back_byte_exact_and_re_decode(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    _, sent = _write(path)
    assert path.exists() and not (tmp_path / "c.mcap.part").exists()
    with Capture(path) as c:
        assert c.complete and c.metadata["source"] == "test" and c.origin_ns == ORIGIN
        assert b"".join(d for _, d in c.raw("imu440")) == b"".join(p for _, p in sent["imu440"])
        _same_reads(list(c.raw("kvh")), sent["kvh"])
        assert [d for _, d in c.raw("can")] == [b"18F02A80#0001020304050607"]
        frames = list(c.frames())
        times = [f.t for f in frames]
        assert times == sorted(times)
        imu = [f for f in frames if isinstance(f, ImuFrame)]
        assert [f.seq for f in imu] == list(range(300))
        assert imu[7].t == pytest.approx(0.07, abs=1e-9)  # the first byte's time, as it was recorded
        assert [f.t for f in frames if isinstance(f, GpsFrame)] == pytest.approx([0.005, 1.005, 2.005])
        assert sum(isinstance(f, HeadingFrame) for f in frames) == 30
        stats = c.decoder_stats("imu440")
        assert stats["frames"] == 300 and stats["checksum_errors"] == 0


class RecordingTap:
    """A tap that keeps what it is shown."""

    def __init__(self) -> None:
        self.channels: dict[int, tuple[str, str, tuple[str, str, bytes] | None]] = {}
        self.messages: list[tuple[str, int, bytes]] = []

    def channel(self, channel_id, topic, message_encoding, schema, metadata) -> None:
        assert channel_id not in self.channels  # each channel announced once, before its messages
        self.channels[channel_id] = (topic, message_encoding, schema)

    def message(self, channel_id, log_time_ns, data) -> None:
        self.messages.append((self.channels[channel_id][0], log_time_ns, data))


def test_a_tap_sees_every_message_the_file_holds_with_its_schema(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    tap = RecordingTap()
    _write(path, tap=tap)
    with open(path, "rb") as f:
        reader = make_reader(f)
        in_file = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages(log_time_order=False)]
        schemas = {ch.topic: (ch.message_encoding, sc) for sc, ch, _ in reader.iter_messages()}
    assert sorted(tap.messages) == sorted(in_file) and len(in_file) > 300
    for topic, encoding, schema in tap.channels.values():
        file_encoding, file_schema = schemas[topic]
        assert encoding == file_encoding
        if file_schema is None:
            assert schema is None, topic
        else:
            assert schema == (file_schema.name, file_schema.encoding, file_schema.data), topic


def test_truth_round_trips_through_locationfix_and_pose(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    _write(path)
    with Capture(path) as c:
        truth = c.solutions("truth")
    want = [_truth(k / 100) for k in range(0, 300, 10)]
    assert len(truth) == len(want)
    np.testing.assert_allclose(truth["t"], [s.t for s in want], atol=1e-9)
    np.testing.assert_allclose(truth["lat"], [s.lat for s in want], rtol=0, atol=1e-15)
    np.testing.assert_allclose(truth["vel_enu"], [s.vel_enu for s in want])
    np.testing.assert_allclose(truth["roll"], [s.roll for s in want], atol=1e-12)
    np.testing.assert_allclose(truth["pitch"], [s.pitch for s in want], atol=1e-12)
    np.testing.assert_allclose(np.unwrap(truth["heading"]), np.unwrap([s.heading for s in want]), atol=1e-12)


def test_decoded_channels_use_the_schema_names_foxglove_needs_and_decode_with_crcs(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    w = CaptureWriter(path, {"source": "test"}, origin_ns=ORIGIN)
    dec = imu440.Decoder(115200)
    for f in dec.feed(b"".join(_imu(k) for k in range(5)), 0.0):
        w.frame(f)
    for f in superstar2.Decoder().feed(_gps(1), 0.5):
        w.frame(f)
    w.frame(HeadingFrame("kvh", "HDM", 0.6, 1.0))
    w.frame(MessageFrame("imu440", "ID", 0.7, {"serial": 1234, "text": "IMU440CA-200"}))
    w.frame(_truth(0.8))
    w.log(0.9, "info", "hello")
    w.close()
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        schemas = {ch.topic: reader.get_summary().schemas[ch.schema_id].name
                   for ch in reader.get_summary().channels.values()}
        decoded = {ch.topic: m for _, ch, _, m in reader.iter_decoded_messages(
            topics=["/imu", "/gps/fix", "/compass/heading", "/truth/fix", "/truth/pose", "/diagnostics"])}
    assert schemas == {"/imu": "navhil.Imu", "/gps/fix": "foxglove.LocationFix",
                       "/compass/heading": "navhil.Heading", "/imu440/messages": "navhil.Frame",
                       "/truth/fix": "foxglove.LocationFix", "/truth/pose": "foxglove.PoseInFrame",
                       "/diagnostics": "foxglove.Log"}
    assert decoded["/imu"].seq == 4 and decoded["/imu"].accel.x == pytest.approx(0.4, abs=3e-3)
    assert decoded["/gps/fix"].latitude == pytest.approx(math.degrees(0.5 + 1e-6), abs=1e-7)
    assert decoded["/gps/fix"].position_covariance_type == 2
    assert decoded["/compass/heading"].heading == 1.0
    assert decoded["/diagnostics"].message == "hello"
    with Capture(path) as c:
        [(t, msg)] = list(c.decoded("/imu440/messages"))
        assert t == pytest.approx(0.7) and msg["fields"]["text"] == "IMU440CA-200"


def test_an_interrupted_capture_keeps_what_was_flushed_and_recovers(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    w, sent = _write(path, close=False)
    w.flush()
    w.raw("imu440", 9.0, _imu(999))  # written after the last flush: may be lost, never corrupts
    cut = tmp_path / "killed.mcap.part"
    shutil.copy(w.part, cut)  # what the disk holds at the moment of a SIGKILL
    w.abandon()
    assert not path.exists()
    with Capture(cut) as c:
        assert not c.complete
        assert b"".join(d for _, d in c.raw("imu440")).startswith(b"".join(p for _, p in sent["imu440"]))
    kept = recover(cut, tmp_path / "fixed.mcap").kept
    assert kept["/imu440/raw"] >= 600 and kept["/kvh/raw"] == 30
    with Capture(tmp_path / "fixed.mcap") as c:
        assert c.complete and c.metadata["source"] == "test"
        _same_reads(list(c.raw("kvh")), sent["kvh"])
        assert len(c.solutions("truth")) == 30


def test_a_capture_cut_inside_a_chunk_reads_up_to_the_cut(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    w, sent = _write(path, close=False)
    w.flush()
    size = w.part.stat().st_size
    _write(tmp_path / "other.mcap")  # unrelated; keeps the writer's file open while we cut a copy
    w.raw("kvh", 5.0, b"$HCHDM,001.0,M*00\r\n" * 2000)
    w.flush()
    cut = tmp_path / "cut.mcap.part"
    cut.write_bytes(w.part.read_bytes()[: size + 100])  # power lost in the middle of the next chunk
    w.abandon()
    with Capture(cut) as c:
        _same_reads(list(c.raw("kvh")), sent["kvh"])


@pytest.mark.parametrize("content", [b"", b"not an mcap file at all", b"\x89MCAP0\r\n"])
def test_what_is_not_a_capture_gets_one_clear_error(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(CaptureError, match=r"bad\.mcap"):
        Capture(path)
    with pytest.raises(CaptureError, match="cannot read"):
        Capture(tmp_path / "missing.mcap")


def test_discard_leaves_nothing_behind(tmp_path: Path) -> None:
    w = CaptureWriter(tmp_path / "x.mcap")
    w.raw("kvh", 0.0, b"$HCHDM,001.0,M*00\r\n")
    w.discard()
    assert list(tmp_path.iterdir()) == []


def test_generated_protobuf_module_matches_the_proto(tmp_path: Path) -> None:
    pytest.importorskip("grpc_tools")
    from tools.capture.schemas.__main__ import HERE, generate

    assert generate(tmp_path).read_text() == (HERE / "navhil_pb2.py").read_text()


def test_navhil_recover_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from tools.cli import main

    w, _ = _write(tmp_path / "c.mcap", close=False, recoverable=True)
    w.flush()
    w.abandon()
    assert main(["recover", str(w.part), "-o", str(tmp_path / "ok.mcap")]) == 0
    assert "/imu440/raw 600" in capsys.readouterr().err
    assert main(["recover", str(tmp_path / "nothing.part"), "-o", str(tmp_path / "x.mcap")]) == 2
    assert "navhil recover:" in capsys.readouterr().err and not (tmp_path / "x.mcap").exists()
