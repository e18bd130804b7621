"""A day's files: ``navhil log --split-duration / --split-size`` writes a run of parts, each a complete
capture of its own, and every reader takes a drive's parts (a folder or a glob) as one capture with each
frame once, also the frames whose bytes a part boundary cut."""

from __future__ import annotations

import json
import re
import subprocess

import pytest

from drivers import registry
from drivers.frames import ImuFrame
from tests.logger_parts import record
from tests.test_logger import (
    FLAGS,
    NAVHIL,
    ROOT,
    decoded_frames,
    ports,  # noqa: F401  (a fixture)
    start_logger,
    stream,
)
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter

PART = re.compile(r"drive-\d{8}T\d{6}-(\d{3})\.mcap")
IMU = "imu440"


def _record_split(ports, tmp_path, seconds: float, *split: str) -> tuple[dict, str]:  # noqa: F811
    folder = tmp_path / "day"
    folder.mkdir()
    return record(ports, folder / "drive.mcap", seconds, *split)


def test_split_parts_are_whole_captures_and_read_as_one_drive_with_every_frame_once(ports, tmp_path):  # noqa: F811
    seconds = 7.0
    streams, err = _record_split(ports, tmp_path, seconds, "--split-duration", "1.5")
    folder = tmp_path / "day"
    names = sorted(p.name for p in folder.iterdir())
    assert all(PART.fullmatch(n) for n in names), names  # no .part left, nothing else written
    assert [int(PART.fullmatch(n).group(1)) for n in names] == list(range(len(names)))
    assert len(names) >= 4, names
    runs = set()
    raw_by_part: dict[str, list[bytes]] = {d: [] for d in FLAGS}
    live_seq: list[int] = []
    for k, n in enumerate(names):
        with Capture(folder / n) as c:  # each part alone: complete, self-describing
            assert c.complete
            part = c.metadata["part"]
            runs.add(part["run"])
            assert part["index"] == k and part["previous"] == (names[k - 1] if k else None)
            assert set(c.devices) == set(FLAGS) and all("baud" in d for d in c.devices.values())
            topics = c.topics()
            if topics.get("/imu440/raw", ("", 0))[1] > 31:  # a part with IMU bytes has its channel
                assert topics["/imu"][0] == "navhil.Imu"
            assert c.records("log")[0]["part"]["last"] == (k == len(names) - 1)
            for d in FLAGS:
                raw_by_part[d].append(b"".join(data for _, data in c.raw(d)))
            live_seq += [m.seq for _, m in c.decoded("/imu")]
    assert len(runs) == 1
    unsplit = {d: decoded_frames(b"".join(streams[d][1]), d) for d in FLAGS}
    for d in FLAGS:  # the raw bytes: each read in exactly one part, in order
        assert b"".join(raw_by_part[d]) == b"".join(streams[d][1]), d
    # the frames the logger wrote live: each IMU packet once across the parts
    assert live_seq == [f.seq for f in unsplit[IMU]]
    # the drive read as one, from the folder and from a glob: the same frames as the unsplit bytes
    for given in (folder, str(folder / "drive-*.mcap")):
        with Capture(given) as c:
            assert len(c.parts) == len(names)
            imu = [f for f in c.frames([IMU]) if isinstance(f, ImuFrame)]
            assert [f.seq for f in imu] == [f.seq for f in unsplit[IMU]]
            assert [f.t for f in imu] == sorted(f.t for f in imu)
            for d in FLAGS:
                assert c.decoder_stats(d)["checksum_errors"] == 0, d
    r = subprocess.run([*NAVHIL, "info", str(folder), "--json"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    imu_topic = next(ch for ch in report["channels"] if ch["topic"] == "/imu")
    assert imu_topic["messages"] == len(unsplit[IMU])
    assert report["parts"] == [str(folder / n) for n in names]
    assert "wrote" in err and "recording goes on in" in err


def _parts_meta(run: str, index: int, previous: str | None) -> dict:
    return {"source": "log", "devices": {IMU: {"baud": registry.get(IMU).baud}},
            "part": {"run": run, "index": index, "previous": previous}}


def test_a_packet_cut_by_a_boundary_is_decoded_once_from_the_drive(tmp_path):
    """The writer is swapped between two reads that each hold half of a packet: the part that gets the
    second half holds the frame; reading the drive decodes the packet once, from both halves."""
    frames = decoded_frames(b"".join(stream(IMU, 0.0, 0.2)[1]), IMU)
    data = b"".join(stream(IMU, 0.0, 0.2)[1])
    cut = len(data) // 2 + 7  # inside a packet (31 bytes each)
    assert cut % 31
    dec = registry.get(IMU).decoder(registry.get(IMU).baud)
    first = tmp_path / "drive-20260101T000000-000.mcap"
    second = tmp_path / "drive-20260101T000001-001.mcap"
    run = "drive-20260101T000000"
    w = CaptureWriter(first, _parts_meta(run, 0, None), recoverable=True)
    got = w.read(IMU, dec, 1.0, data[:cut], 1.1)
    w.close()
    w = CaptureWriter(second, _parts_meta(run, 1, first.name), recoverable=True)
    got += w.read(IMU, dec, 1.1, data[cut:], 1.2)
    w.close()
    assert [f.seq for f in got] == [f.seq for f in frames]
    with Capture(first) as a, Capture(second) as b:
        n_a, n_b = a.topics()["/imu"][1], b.topics()["/imu"][1]
        assert n_a + n_b == len(frames) and n_a == cut // 31  # the cut packet is in the second part
    with Capture(tmp_path) as c:
        assert [f.seq for f in c.frames([IMU])] == [f.seq for f in frames]
    csv = tmp_path.parent / "imu.csv"
    r = subprocess.run([*NAVHIL, "export", str(tmp_path), "--topic", "/imu", "--csv", "-o", str(csv)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert len(csv.read_text().splitlines()) == 1 + len(frames)
    # hil-test replays the drive's raw reads, the cut packet's two halves included, into a logger
    r = subprocess.run([*NAVHIL, "hil-test", str(tmp_path / "drive-*.mcap"), "--json"], cwd=ROOT,
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)["devices"][IMU]
    assert got["sent"] == got["received"] == len(frames) and got["lost"] == got["duplicated"] == 0


def test_a_folder_of_two_runs_or_of_captures_that_are_not_parts_is_refused(tmp_path):
    for run, name in (("drive-20260101T000000", "drive-20260101T000000-000.mcap"),
                      ("drive-20260102T000000", "drive-20260102T000000-000.mcap")):
        CaptureWriter(tmp_path / name, _parts_meta(run, 0, None)).close()
    r = subprocess.run([*NAVHIL, "info", str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "2 runs" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = subprocess.run([*NAVHIL, "info", str(tmp_path / "drive-20260102T*.mcap")], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    plain = tmp_path / "plain"
    plain.mkdir()
    for n in ("a.mcap", "b.mcap"):
        CaptureWriter(plain / n, {"source": "test"}).close()
    r = subprocess.run([*NAVHIL, "info", str(plain)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "not a part of a split drive" in r.stderr
    r = subprocess.run([*NAVHIL, "info", str(tmp_path / "nothing-*.mcap")], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "matches no file" in r.stderr


def test_a_missing_part_is_told_and_the_rest_read(tmp_path):
    run = "drive-20260101T000000"
    for k in (0, 2):
        CaptureWriter(tmp_path / f"{run}-{k:03d}.mcap", _parts_meta(run, k, None)).close()
    told = []
    with Capture(tmp_path, warn=told.append) as c:
        assert len(c.parts) == 2
    assert any("001" in t and "not there" in t for t in told), told


@pytest.mark.parametrize("argv, words", [
    (["--split-size", "0"], "--split-size"),
    (["--split-duration", "-1"], "--split-duration"),
    (["--split-size", "1e-9"], "less than one byte"),
    (["--keep-free", "1e9"], "not less than the whole disk"),
])
def test_bad_split_options_are_one_line_before_any_port_is_opened(tmp_path, argv, words):
    r = subprocess.run([*NAVHIL, "log", "--imu", str(tmp_path / "no-such-port"), "-o",
                        str(tmp_path / "d.mcap"), "--method", "none", *argv], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert words in r.stderr and "Traceback" not in r.stderr
    assert "no-such-port" not in r.stderr  # refused before the port was tried
    assert not list(tmp_path.glob("*.mcap*"))


@pytest.mark.parametrize("line, words", [
    ("split_size = 0", "split_size must be a finite number above 0"),
    ("split_duration = -5.0", "split_duration must be a finite number above 0"),
    ("keep_free = 1e300", "not less than the whole disk"),
    ('split_size = "big"', "split_size must be a number"),
])
def test_bad_split_keys_in_the_rig_file_are_one_line(tmp_path, line, words):
    rig = tmp_path / "rig.toml"
    rig.write_text(f'output = "{tmp_path / "d.mcap"}"\n{line}\n[imu]\nport = "{tmp_path / "no-such-port"}"\n')
    r = subprocess.run([*NAVHIL, "log", "--config", str(rig), "--method", "none"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and words in r.stderr and r.stderr.count("\n") == 1, r.stderr


def test_a_part_left_by_a_killed_run_is_named_and_left_alone(ports, tmp_path):  # noqa: F811
    folder = tmp_path / "day"
    folder.mkdir()
    left = folder / "drive-20260101T000000-004.mcap.part"
    left.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 100)
    proc = start_logger(ports, folder / "drive.mcap", "--method", "none", "--no-setup", "--split-duration",
                        "60", "--duration", "1.5")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert f"{left} is left from an interrupted run" in err and "navhil recover" in err
    assert left.read_bytes() == b"\x89MCAP0\r\n" + b"\0" * 100
    (part,) = [p for p in folder.iterdir() if p != left]
    assert PART.fullmatch(part.name)
    with Capture(folder) as c:  # the .part is not read as a part of the drive
        assert c.parts == [part]


def test_a_replayed_drive_into_a_split_logger_loses_and_duplicates_nothing(tmp_path):
    """The bench that replays a capture into the real logger (hil-test's), the logger splitting every
    second: every frame sent is received once, across the parts."""
    from tools.bench.logger_unit import compare, replay_into_logger

    plan = {d: list(zip(*stream(d, 0.0, 5.0), strict=True)) for d in FLAGS}
    rates = {d: registry.get(d).baud for d in FLAGS}
    result, got, _ = replay_into_logger(plan, rates, 1.0, tmp_path, ["--split-duration", "1"])
    parts = sorted(tmp_path.glob("replayed-*.mcap"))
    assert len(parts) >= 5 and not list(tmp_path.glob("*.part"))
    report = compare(result, got, rates)
    for d, r in report["devices"].items():
        assert r["sent"] > 0 and r["received"] == r["sent"], (d, r)
        assert r["lost"] == r["duplicated"] == r["altered"] == 0, (d, r)
