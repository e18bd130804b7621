"""The gateway's CAN output (tools.logger.recorder.CanOut) on an slcan adapter that misbehaves: one that
stops reading costs frames, counted, never the logger's loop; the adapter's answers, which python-can
never reads on an output, do not pile up; an adapter that went first does not fail the close."""

from __future__ import annotations

import fcntl
import os
import select
import struct
import termios
import threading
import time
from pathlib import Path

from drivers.frames import ImuFrame
from tools.logger.recorder import CanOut

SAMPLE = ImuFrame("imu440", "S1", 0.0, (0.1, 0.2, -9.8), (0.01, 0.0, -0.01), 30.0, (30.0, 30.0, 30.0),
                  None, 0, 1)


def _adapter(tmp_path: Path) -> tuple[int, int, str]:
    master, slave = os.openpty()
    link = tmp_path / "out-can"
    link.symlink_to(os.ttyname(slave))
    return master, slave, f"slcan:{link}@500000"


def _read_until(fd: int, want: bytes, timeout: float = 5.0) -> bytes:
    """What the pty's other end gives until ``want`` is in it (a pty hands written bytes over a little
    later, so one read may come before the last write's bytes) or ``timeout`` s pass."""
    got = b""
    deadline = time.monotonic() + timeout
    while want not in got and time.monotonic() < deadline:
        if select.select([fd], [], [], 0.05)[0]:
            got += os.read(fd, 4096)
    return got


def _waiting(fd: int) -> int:
    return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]


def test_an_adapter_that_stops_reading_costs_frames_not_the_loop(tmp_path: Path) -> None:
    master, slave, spec = _adapter(tmp_path)
    out = CanOut(spec)
    done = threading.Event()

    def send() -> None:  # far more than the pty holds: without a timeout the send blocks for ever
        for _ in range(400):
            out.imu(SAMPLE)
            if out.failed >= 5:
                break
        done.set()

    t = threading.Thread(target=send, daemon=True)
    t.start()
    t.join(60)
    try:
        assert done.is_set(), "a send blocked on an adapter that does not read"
        assert out.failed >= 5 and out.sent > 0 and out.last_error
    finally:
        os.close(master)  # the adapter goes first
        out.close()
        os.close(slave)


def test_the_adapters_answers_are_thrown_away(tmp_path: Path) -> None:
    master, slave, spec = _adapter(tmp_path)
    out = CanOut(spec)
    try:
        os.write(master, b"z\r" * 2000)  # what an adapter answers to frames sent
        deadline = time.monotonic() + 5.0
        while _waiting(slave) < 4000 and time.monotonic() < deadline:  # a pty hands bytes over soon after
            time.sleep(0.01)
        assert _waiting(slave) == 4000
        out.imu(SAMPLE)
        assert _waiting(slave) == 0 and out.sent == 2 and out.failed == 0
        assert b"T" in _read_until(master, b"T")  # and the frames went out
    finally:
        out.close()
        os.close(master)
        os.close(slave)
