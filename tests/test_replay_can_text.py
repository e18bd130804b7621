"""A capture whose ``/can/raw`` holds text that is no CAN frame replays (``navhil replay``, ``hil-test``):
the bench's schedules keep every CAN frame in order, leave the unreadable text out and say so as one
damage entry; what a unit recorded reads back the same way, without a traceback."""

from __future__ import annotations

from pathlib import Path

from drivers.frames import ImuFrame
from drivers.j1939.codec import imu_messages
from tools.bench.checks import read_record
from tools.capture.codecs import can_text
from tools.capture.writer import CaptureWriter
from tools.logger.bench import schedules

BAD = [b"hello", b"\xff\xfe#00", b"18F02A80#GG", b"3FFFFFFFF#00"]


def _capture(path: Path) -> list[tuple[float, bytes]]:
    good = []
    with CaptureWriter(path, {"source": "test", "devices": {"can": {"bus": "virtual@250000"}}}) as w:
        for k in range(10):
            f = ImuFrame("imu440", "S1", k * 0.01, (0.1, 0.2, 9.8), (0.01, 0.02, 0.03))
            for j, m in enumerate(imu_messages(f, source=0x80)):
                t = k * 0.01 + j * 1e-4
                w.raw("can", t, can_text(m))
                good.append((t, can_text(m)))
            if k < len(BAD):
                w.raw("can", k * 0.01 + 0.004, BAD[k])
    return good


def test_text_that_is_no_can_frame_is_left_out_of_the_replay_and_told(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    good = _capture(path)
    damage: list = []
    plans, rates = schedules(path, damage=damage)
    sent = plans["can"]
    assert [round(t, 6) for t, _ in sent] == [round(t, 6) for t, _ in good]
    assert [can_text(m) for _, m in sent] == [text for _, text in good]
    assert rates["can"] == 250000
    (entry,) = damage
    assert entry["messages_lost"] == len(BAD) and entry["topics"] == {"/can/raw": len(BAD)}
    assert entry["start"] == 0.004 and abs(entry["end"] - 0.034) < 1e-9
    recorded = read_record(str(path), ["can"])["can"]
    assert [can_text(m) for _, m in recorded] == [text for _, text in good]


def test_a_clean_capture_tells_no_damage(tmp_path: Path) -> None:
    path = tmp_path / "c.mcap"
    with CaptureWriter(path, {"source": "test", "devices": {"can": {}}}) as w:
        f = ImuFrame("imu440", "S1", 0.0, (0.1, 0.2, 9.8), (0.01, 0.02, 0.03))
        for m in imu_messages(f, source=0x80):
            w.raw("can", 0.0, can_text(m))
    damage: list = []
    schedules(path, damage=damage)
    assert damage == []
