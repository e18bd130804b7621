"""Nothing lost: a damaged chunk costs only itself, recover walks past damage to every chunk that
verifies, no command writes, truncates or removes its input, and a file another process is writing is
never replaced."""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.frames import ImuFrame
from tools.capture import CaptureError
from tools.capture.mcap_scan import McapFile
from tools.capture.reader import Capture
from tools.capture.recover import recover
from tools.capture.writer import CaptureWriter

ROOT = Path(__file__).resolve().parents[1]
NAVHIL = [sys.executable, "-m", "tools.cli"]
SECONDS = 20.0


def navhil(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*NAVHIL, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    from firmware_sim.streams import drive as make_drive
    from tools.capture.simulated import write_capture

    path = tmp_path_factory.mktemp("drive") / "drive.mcap"
    write_capture(make_drive("suburban", seed=1, duration=SECONDS), path)
    return path


def imu_seqs(path: Path) -> list[int]:
    with Capture(path, warn=lambda _: None) as c:
        return [f.seq for f in c.frames(["imu440"]) if isinstance(f, ImuFrame)]


def middle_chunk(path: Path) -> tuple[int, int]:
    """(offset, length) of the middle one of the chunks that hold the IMU's raw bytes."""
    mf = McapFile(path)
    try:
        imu = {cid for cid, ch in mf.channels.items() if ch.topic == "/imu440/raw"}
        refs = [r for r in mf.chunks if r.channels & imu]
        ref = refs[len(refs) // 2]
        return ref.offset, ref.length
    finally:
        mf.close()


def flip(src: Path, dst: Path, at: int) -> None:
    data = bytearray(src.read_bytes())
    data[at] ^= 0x10
    dst.write_bytes(bytes(data))


def test_every_writer_cuts_chunks_at_about_a_second(drive: Path) -> None:
    mf = McapFile(drive)
    try:
        spans = [(r.end_ns - r.start_ns) / 1e9 for r in mf.chunks]
    finally:
        mf.close()
    assert len(spans) > 3 * SECONDS  # three devices' streams, about a chunk a second each
    assert max(spans) <= 1.0


def test_one_flipped_bit_costs_about_a_second_and_every_reader_says_so(drive: Path, tmp_path: Path) -> None:
    offset, length = middle_chunk(drive)
    bad = tmp_path / "bad.mcap"
    flip(drive, bad, offset + length // 2)
    told: list[str] = []
    with Capture(bad, warn=told.append) as c:
        seqs = [f.seq for f in c.frames(["imu440"]) if isinstance(f, ImuFrame)]
        damage = c.damage()
    want = imu_seqs(drive)
    assert len(damage) == 1 and len(told) == 1 and "damaged" in told[0]
    assert damage[0]["messages_lost"] > 0 and damage[0]["offset"] == offset
    assert set(seqs) <= set(want)
    assert 0 < len(want) - len(seqs) <= 1.2 * 100  # at most about a second of a 100 Hz IMU
    r = navhil("info", str(bad))
    assert "Traceback" not in r.stderr and "damaged" in r.stderr and "messages lost" in r.stderr, r.stderr


def test_recover_walks_past_damage_to_every_later_chunk(drive: Path, tmp_path: Path) -> None:
    offset, length = middle_chunk(drive)
    bad = tmp_path / "bad.mcap"
    flip(drive, bad, offset + length // 2)
    before = bad.read_bytes()
    fixed = tmp_path / "fixed.mcap"
    r = navhil("recover", str(bad), "-o", str(fixed), "--json")
    assert r.returncode == 0, r.stderr
    assert bad.read_bytes() == before  # the input is only read
    assert "damaged" in r.stderr and "messages lost" in r.stderr
    seqs, want = imu_seqs(fixed), imu_seqs(drive)
    assert set(seqs) <= set(want) and 0 < len(want) - len(seqs) <= 120
    assert max(seqs) == max(want)  # the chunks after the damage are all there


def test_a_damaged_length_field_is_walked_past_to_the_next_chunk(drive: Path, tmp_path: Path) -> None:
    offset, _ = middle_chunk(drive)
    data = bytearray(drive.read_bytes())
    data[offset + 1:offset + 9] = (2**40).to_bytes(8, "little")  # the chunk's record length, ruined
    cut = tmp_path / "cut.mcap.part"
    cut.write_bytes(bytes(data[: len(data) * 3 // 4]))  # and no summary: the walk must find its way
    fixed = tmp_path / "fixed.mcap"
    rec = recover(cut, fixed)
    assert rec.lost and rec.lost[0]["offset"] == offset
    seqs, want = imu_seqs(fixed), imu_seqs(drive)
    assert set(seqs) <= set(want) and len(seqs) > 0.6 * len(want)


def test_a_recording_cut_at_half_keeps_nearly_half(drive: Path, tmp_path: Path) -> None:
    cut = tmp_path / "half.mcap.part"
    cut.write_bytes(drive.read_bytes()[: drive.stat().st_size // 2])
    with Capture(cut, warn=lambda _: None) as c:
        assert not c.complete and c.damage() == []
    fixed = tmp_path / "fixed.mcap"
    r = navhil("recover", str(cut), "-o", str(fixed))
    assert r.returncode == 0, r.stderr
    with Capture(fixed) as c:
        n = c.topics()["/imu440/raw"][1]
    with Capture(drive) as c:
        total = c.topics()["/imu440/raw"][1]
    # the simulated devices' streams are written one after the other; cut at half the bytes, the IMU's
    # (the first and largest) is most of what was kept: chunks of a second lose at most about a second
    assert n >= 0.5 * total


@pytest.mark.parametrize("command", ["recover", "convert"])
def test_name_part_to_name_keeps_the_input(drive: Path, tmp_path: Path, command: str) -> None:
    part = tmp_path / "k.mcap.part"
    part.write_bytes(drive.read_bytes()[: drive.stat().st_size * 2 // 3])
    before = part.read_bytes()
    extra = ["--no-progress"] if command == "convert" else []
    r = navhil(command, str(part), "-o", str(tmp_path / "k.mcap"), *extra)
    assert r.returncode in (0, 1), r.stderr  # convert says 1: its input was truncated
    assert "Traceback" not in r.stderr
    assert part.read_bytes() == before
    mask = os.umask(0)
    os.umask(mask)
    assert (tmp_path / "k.mcap").stat().st_mode & 0o777 == 0o666 & ~mask  # as open() makes a file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.mcap", "k.mcap.part"]  # no temporaries left


@pytest.mark.parametrize("command", ["recover", "convert"])
def test_output_into_an_input_or_a_file_being_written_is_refused(drive: Path, tmp_path: Path,
                                                                 command: str) -> None:
    src = tmp_path / "in.mcap"
    shutil.copy(drive, src)
    before = src.read_bytes()
    r = navhil(command, str(src), "-o", str(src))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert src.read_bytes() == before
    live = tmp_path / "live.mcap.part"
    w = CaptureWriter(tmp_path / "live.mcap", {"source": "test"}, recoverable=True)
    try:
        w.raw("kvh", 0.0, b"$HCHDM,001.0,M*00\r\n")
        w.flush()
        size = live.stat().st_size
        r = navhil(command, str(src), "-o", str(live))
        assert r.returncode == 2 and "being written by another process" in r.stderr, r.stderr
        assert live.stat().st_size == size and os.path.samefile(live, w.part)
    finally:
        w.close()


def test_the_logger_part_is_made_new_and_locked(tmp_path: Path) -> None:
    w = CaptureWriter(tmp_path / "x.mcap", {"source": "test"}, recoverable=True)
    try:
        with open(w.part, "rb") as f, pytest.raises(BlockingIOError):
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(CaptureError, match="exists"):
            CaptureWriter(tmp_path / "x.mcap", {"source": "test"}, recoverable=True)
        assert w.part.stat().st_size > 0  # header and metadata are on disk from the start
    finally:
        w.close()
    assert (tmp_path / "x.mcap").exists() and not w.part.exists()


def test_a_recovery_that_keeps_nothing_is_exit_1_and_writes_nothing(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap.part"
    w = CaptureWriter(tmp_path / "empty.mcap", {"source": "test"}, recoverable=True)
    w.abandon()  # a logger killed before its first message: header and metadata only
    assert w.part == empty and empty.stat().st_size > 0
    r = navhil("recover", str(empty), "-o", str(tmp_path / "out.mcap"))
    assert r.returncode == 1 and "nothing recovered" in r.stderr, r.stderr
    assert not (tmp_path / "out.mcap").exists() and empty.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.mcap.part"]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_hostile_bytes_never_raise_and_never_invent_a_message(small_capture: tuple[Path, set], tmp_path: Path,
                                                              data: st.DataObject) -> None:
    src, sent = small_capture
    data_sent = {d for _, d in sent}
    raw = bytearray(src.read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        kind = data.draw(st.sampled_from(["flip", "zero", "garbage", "cut", "insert"]))
        at = data.draw(st.integers(8, len(raw) - 1))
        n = data.draw(st.integers(1, 64))
        if kind == "flip":
            raw[at] ^= 1 << data.draw(st.integers(0, 7))
        elif kind == "zero":
            raw[at:at + n] = bytes(len(raw[at:at + n]))
        elif kind == "garbage":
            raw[at:at + n] = data.draw(st.binary(min_size=n, max_size=n))
        elif kind == "cut":
            del raw[at:]
        else:
            raw[at:at] = data.draw(st.binary(min_size=1, max_size=n))
        if len(raw) < 16:
            break
    bad = tmp_path / "hostile.mcap"
    bad.write_bytes(bytes(raw))
    out = tmp_path / "out.mcap"
    out.unlink(missing_ok=True)
    try:
        with Capture(bad, warn=lambda _: None) as c:
            assert {d for _, d in c.raw("kvh")} <= data_sent
            c.verify()
    except CaptureError:
        pass
    try:
        recover(bad, out)
    except CaptureError:
        return
    with Capture(out, warn=lambda _: None) as c:  # times rest on metadata, which has no CRC: bytes only
        assert {d for _, d in c.raw("kvh")} <= data_sent


@pytest.fixture(scope="module")
def small_capture(tmp_path_factory) -> tuple[Path, set]:
    path = tmp_path_factory.mktemp("small") / "small.mcap"
    sent = set()
    w = CaptureWriter(path, {"source": "test", "devices": {"kvh": {"baud": 4800}}})
    for k in range(400):
        line = f"$HCHDM,{k % 360:05.1f},M*00\r\n".encode()
        w.raw("kvh", k * 0.01, line)
        sent.add((round(k * 0.01 * 1e9) / 1e9, line))
    w.close()
    return path, sent


@pytest.mark.parametrize("command", ["simulate", "convert"])
def test_a_full_disk_is_one_line_and_leaves_nothing(drive: Path, small_disk: Path, command: str) -> None:
    out = small_disk / "x.mcap"
    before = sorted(p.name for p in small_disk.iterdir())
    if command == "simulate":
        r = navhil("simulate", "suburban", "--duration", "60", "--no-progress", "-o", str(out))
    else:
        r = navhil("convert", str(drive), "--no-progress", "-o", str(out))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0], r.stderr
    assert sorted(p.name for p in small_disk.iterdir()) == before


def test_info_lists_the_damage_in_its_json_and_exits_1(drive: Path, tmp_path: Path) -> None:
    offset, length = middle_chunk(drive)
    bad = tmp_path / "bad.mcap"
    flip(drive, bad, offset + length // 2)
    r = navhil("info", str(bad), "--json")
    assert r.returncode == 1, r.stderr
    [d] = json.loads(r.stdout)["damage"]
    assert d["offset"] == offset and d["messages_lost"] > 0 and d["topics"]["/imu440/raw"] > 0
    assert "Traceback" not in r.stderr and "navhil recover" in r.stderr
    r = navhil("info", str(drive), "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["damage"] == []


def test_evaluate_says_in_its_json_what_it_skipped(tmp_path: Path) -> None:
    from firmware_sim.streams import drive as make_drive
    from tools.capture.simulated import write_capture

    good = tmp_path / "drive.mcap"
    write_capture(make_drive("suburban", seed=1, duration=150.0), good)
    offset, length = middle_chunk(good)
    bad = tmp_path / "bad.mcap"
    flip(good, bad, offset + length // 2)
    r = navhil("evaluate", str(bad), "--methods", "kf", "--outage-length", "20", "--outages", "120", "--json")
    assert r.returncode == 0, r.stderr
    [d] = json.loads(r.stdout)["damage"]
    assert d["offset"] == offset and "damaged" in r.stderr


@pytest.mark.parametrize("command", ["plot", "evaluate", "convert", "export"])
def test_a_message_that_does_not_decode_with_its_schema_is_one_line(tmp_path: Path, command: str) -> None:
    from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix

    path = tmp_path / "garbled.mcap"
    w = CaptureWriter(path, {"source": "test"})
    channel = w._channel("/truth/fix", "protobuf", w._schema(LocationFix.DESCRIPTOR))
    for k in range(20):
        w._add(channel, k * 10**8, b"\xff\xff\xff garbage, not a LocationFix")
    w.close()
    argv = {"plot": ["plot", str(path), "-o", str(tmp_path / "plots")],
            "evaluate": ["evaluate", str(path)],
            "convert": ["convert", str(path), "--no-progress", "-o", str(tmp_path / "out.mcap")],
            "export": ["export", str(path), "--topic", "/truth/fix", "--csv", "-o", str(tmp_path / "x.csv")]}
    r = navhil(*argv[command])
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "does not decode" in r.stderr, r.stderr
