"""``navhil decode`` as a user runs it: real bytes in, JSON lines out, one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tty
from pathlib import Path

import pytest

from drivers.imu440 import packet
from tests.test_imu440 import S1_UPSIDE_DOWN
from tests.test_logger import wait_open

NAVHIL = [sys.executable, "-m", "tools.cli"]
ROOT = Path(__file__).resolve().parent.parent


def _navhil(*args: str, stdin: bytes = b"") -> subprocess.CompletedProcess:
    return subprocess.run([*NAVHIL, *args], input=stdin, capture_output=True, cwd=ROOT, timeout=60)


def test_decode_file_prints_frames_and_stats(tmp_path: Path) -> None:
    dump = tmp_path / "imu.bin"
    dump.write_bytes(b"junk" + S1_UPSIDE_DOWN + packet("PK") + S1_UPSIDE_DOWN[:10])
    r = _navhil("decode", "--device", "imu440", str(dump))
    assert r.returncode == 0, r.stderr
    lines = [json.loads(x) for x in r.stdout.decode().splitlines()]
    assert [(x["type"], x["kind"]) for x in lines] == [("ImuFrame", "S1"), ("MessageFrame", "PK")]
    assert lines[0]["accel"][2] == pytest.approx(3277 * 20 / 65536 * 9.80665) and lines[0]["t"] is None
    stats = json.loads(r.stderr.decode().strip().splitlines()[-1])
    assert stats["frames"] == 2 and stats["bytes_in"] == 4 + 31 + 7 + 10
    assert stats["bytes_discarded"] == 14


def test_decode_stdin() -> None:
    r = _navhil("decode", "--device", "imu440", "-", stdin=packet("SR"))
    assert r.returncode == 0 and json.loads(r.stdout)["kind"] == "SR"


def test_decode_from_a_port_carries_times() -> None:
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    proc = subprocess.Popen([*NAVHIL, "decode", "--device", "imu440", "--port", os.ttyname(slave),
                             "--duration", "4"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        wait_open(proc, [os.ttyname(slave)])  # opening a port flushes what was written before
        os.write(master, S1_UPSIDE_DOWN * 3)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, err
    lines = [json.loads(x) for x in out.decode().splitlines()]
    assert len(lines) == 3 and all(isinstance(x["t"], float) for x in lines)
    assert lines[0]["t"] < lines[1]["t"] < lines[2]["t"]


def _one_line_error(r: subprocess.CompletedProcess, *words: str) -> None:
    err = r.stderr.decode().strip()
    assert r.returncode == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err


def test_unknown_device(tmp_path: Path) -> None:
    _one_line_error(_navhil("decode", "--device", "garmin", "-"), "unknown device", "imu440")


def test_unreadable_file(tmp_path: Path) -> None:
    _one_line_error(_navhil("decode", "--device", "imu440", str(tmp_path / "nope.bin")), "cannot read")
    _one_line_error(_navhil("decode", "--device", "imu440", str(tmp_path)), "cannot read")


def test_port_that_does_not_exist() -> None:
    _one_line_error(_navhil("decode", "--device", "imu440", "--port", "/dev/ttyUSB99"), "cannot open")
