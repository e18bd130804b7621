"""navhil info (counts, rates, span, decoder statistics, gaps) and navhil export (CSV that reads back into
the same values) on captures made by navhil convert."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from drivers import registry
from drivers.frames import ImuFrame, MessageFrame
from tests.test_convert import UTC0, gps_message, imu_packet, make_dumps
from tools.capture.convert import convert
from tools.capture.export import export_csv
from tools.capture.info import gaps, info
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter
from tools.cli import main


@pytest.fixture
def converted(tmp_path: Path) -> Path:
    out = tmp_path / "c.mcap"
    convert(list(make_dumps(tmp_path / "in", 10).values()), out)
    return out


def test_info_counts_rates_span_and_decoders(converted: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(converted), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    ch = {c["topic"]: c for c in r["channels"]}
    assert ch["/imu"]["messages"] == 1000 and ch["/imu"]["rate_hz"] == pytest.approx(100.0)
    assert ch["/gps/fix"]["messages"] == 10 and ch["/gps/fix"]["rate_hz"] == pytest.approx(1.0)
    assert ch["/imu440/raw"]["schema"] == "(raw bytes)" and ch["/gps/fix"]["schema"] == "foxglove.LocationFix"
    assert r["complete"] and r["start"] == 0.0 and r["duration"] == pytest.approx(9.99)
    assert r["start_utc"] == "2026-06-01T08:00:00.000Z"
    assert r["decoders"]["imu440"]["frames"] == 1000 and r["decoders"]["kvh"]["checksum_errors"] == 0
    raw = [c for c in r["channels"] if c["schema"] == "(raw bytes)"]
    assert len(raw) == 3 and all(c["gaps"] is None and c["longest_gaps"] is None for c in raw)
    assert all(c["gaps"] == 0 for c in r["channels"] if c not in raw and c["topic"] != "/diagnostics")
    assert "counter" in r["devices"]["imu440"]["time"]
    assert main(["info", str(converted)]) == 0
    text = capsys.readouterr().out
    assert "/imu440/raw" in text and "decoder superstar2: bytes_in 770, frames 10" in text


def test_info_lists_a_raw_channel_it_has_no_decoder_for(converted: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    """A capture from a newer rig (a device this version does not know) is read, not refused: its raw
    bytes are counted like any channel and named as not decoded."""
    out = tmp_path / "newer.mcap"
    with CaptureWriter(out, {"devices": {"sonar": {"baud": 9600}}}) as w:
        for k in range(5):
            w.raw("sonar", 0.1 * k, b"$SONAR,%d*00\r\n" % k)
    assert main(["info", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["undecoded"] == ["sonar"] and r["decoders"] == {}
    assert {c["topic"]: c["messages"] for c in r["channels"]}["/sonar/raw"] == 5
    assert main(["info", str(out)]) == 0
    assert "decoder sonar: none in this version" in capsys.readouterr().out


def test_info_finds_the_packets_a_dump_lost(tmp_path: Path) -> None:
    seqs = [*range(0, 300), *range(500, 800)]  # 200 packets (2 s) never arrived
    dump = tmp_path / "imu.bin"
    dump.write_bytes(b"".join(imu_packet(k, s) for k, s in enumerate(seqs)))
    out = tmp_path / "c.mcap"
    convert([dump], out)
    r = info(out)
    imu = next(c for c in r["channels"] if c["topic"] == "/imu")
    assert imu["gaps"] == 1
    [gap] = imu["longest_gaps"]
    assert gap["t"] == pytest.approx(2.99) and gap["length"] == pytest.approx(2.01)
    assert r["decoders"]["imu440"]["packets_lost"] == 200


def test_raw_reads_have_no_gaps_their_decoded_frames_do(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    # as a port delivers a 1 Hz receiver: each message in three reads 4 ms apart, then a second of
    # silence; seconds 8-12 never came
    out = tmp_path / "log.mcap"
    dec = registry.get("superstar2").decoder(19200)
    with CaptureWriter(out, {"devices": {"superstar2": {"baud": 19200}}}, origin_ns=UTC0 * 10**9) as w:
        for k in [*range(0, 8), *range(13, 20)]:
            msg = gps_message(k)
            for i, t in enumerate((k, k + 0.004, k + 0.008)):
                chunk = msg[i * len(msg) // 3:(i + 1) * len(msg) // 3]
                w.raw("superstar2", t, chunk)
                w.frames(dec.feed(chunk, t))
    r = info(out)
    ch = {c["topic"]: c for c in r["channels"]}
    assert ch["/superstar2/raw"]["messages"] == 45
    assert (ch["/superstar2/raw"]["gaps"], ch["/superstar2/raw"]["longest_gaps"]) == (None, None)
    fix = ch["/gps/fix"]
    assert fix["messages"] == 15 and fix["gaps"] == 1
    [gap] = fix["longest_gaps"]
    assert gap["t"] == pytest.approx(7.0) and gap["length"] == pytest.approx(6.0)
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out.splitlines()
    assert next(line for line in text if line.startswith("/superstar2/raw")).split()[-1] == "-"
    assert [line for line in text if line.startswith("gaps ")] == [
        "gaps /gps/fix: 1 (6.000 s); longest 6.000 s at 7.000"]


def test_gaps_longest_first_and_none_in_a_steady_stream() -> None:
    t = np.concatenate([np.arange(0, 1, 0.01), np.arange(1.5, 2, 0.01), np.arange(3, 4, 0.01)])
    found = gaps(t)
    assert [round(g["length"], 2) for g in found] == [1.01, 0.51]
    assert gaps(np.arange(0, 10, 0.01)) == [] and gaps(np.array([0.0, 5.0])) == []


def test_info_on_a_truncated_capture_says_so(converted: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(converted.read_bytes()[: converted.stat().st_size // 2])
    assert main(["info", str(cut), "--json"]) == 1
    out = capsys.readouterr()
    assert json.loads(out.out)["complete"] is False
    assert out.err.strip().startswith("navhil info:") and "truncated" in out.err
    assert main(["info", str(tmp_path / "none.mcap")]) == 2
    csv_path = tmp_path / "cut.csv"
    assert main(["export", str(cut), "--topic", "/imu440/raw", "--csv", "-o", str(csv_path)]) == 1
    assert "truncated" in capsys.readouterr().err
    with csv_path.open() as f:
        data = b"".join(bytes.fromhex(r["hex"]) for r in csv.DictReader(f))
    assert data and (tmp_path / "in" / "imu.bin").read_bytes().startswith(data)


def test_convert_then_export_round_trip(converted: Path, tmp_path: Path) -> None:
    csv_path = tmp_path / "imu.csv"
    assert main(["export", str(converted), "--topic", "/imu", "--csv", "-o", str(csv_path)]) == 0
    with csv_path.open() as f:
        table = list(csv.DictReader(f))
    with Capture(converted) as c:
        frames = [f for f in c.frames(["imu440"]) if isinstance(f, ImuFrame)]
    assert len(table) == len(frames) == 1000
    for row, f in zip(table, frames, strict=True):
        assert float(row["t"]) == pytest.approx(f.t, abs=1e-9) and int(row["seq"]) == f.seq
        assert (float(row["accel.x"]), float(row["accel.y"]), float(row["accel.z"])) == f.accel
        assert (float(row["gyro.x"]), float(row["gyro.y"]), float(row["gyro.z"])) == f.gyro
        assert row["kind"] == "S1" and float(row["temperature"]) == f.temperature
    raw = io.StringIO()
    export_csv(converted, "/superstar2/raw", raw)
    raw.seek(0)
    data = b"".join(bytes.fromhex(r["hex"]) for r in csv.DictReader(raw))
    assert data == (tmp_path / "in" / "gps.bin").read_bytes()


def test_export_reads_into_pandas_with_enums_by_name(converted: Path, tmp_path: Path) -> None:
    pd = pytest.importorskip("pandas")
    buf = io.StringIO()
    export_csv(converted, "/gps/fix", buf)
    buf.seek(0)
    df = pd.read_csv(buf)
    assert len(df) == 10 and list(df["t"]) == pytest.approx(list(range(10)))
    assert set(df["position_covariance_type"]) == {"DIAGONAL_KNOWN"} and set(df["metadata.mode"]) == {"3d"}
    assert df["latitude"].iloc[0] == pytest.approx(np.degrees(0.5))
    assert df["timestamp"].iloc[3] == pytest.approx(UTC0 + 3)


def test_export_of_json_frames_and_missing_topics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "m.mcap"
    with CaptureWriter(path, {"source": "test"}) as w:
        w.frame(MessageFrame("imu440", "ID", 0.5, {"serial": 1234, "model": "IMU440CA-200"}))
        w.frame(MessageFrame("imu440", "VR", 0.7, {"major": 1}))
    buf = io.StringIO()
    assert export_csv(path, "/imu440/messages", buf) == 2
    buf.seek(0)
    rows = list(csv.DictReader(buf))
    assert rows[0]["fields.serial"] == "1234" and rows[0]["fields.major"] == ""
    assert rows[1]["fields.major"] == "1"
    assert main(["export", str(path), "--topic", "/imu", "--csv", "-o", str(tmp_path / "x.csv")]) == 2
    assert "no topic /imu" in capsys.readouterr().err and not list(tmp_path.glob("x.csv*"))
