"""The pty line and the demo: bytes written by a separate paced process arrive complete and on time; the
demo runs the whole rig (simulated devices live on ptys, the real logger with live fusion) and the real
drive's IMU through a paced pty."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from drivers import ports
from drivers.frames import GpsFrame, HeadingFrame, ImuFrame
from drivers.imu440 import Decoder, packet
from hil.vserial import PtyPair, start_paced_writer
from tools.capture.reader import Capture

ROOT = Path(__file__).resolve().parent.parent


def test_paced_writer_keeps_the_line_rate_and_schedule() -> None:
    baud = 9600
    chunk = packet("CH", bytes(93))  # 100 bytes: 104 ms on a 9600 baud line
    times = [0.0, 0.05, 0.5]  # the second is due while the first is still on the line
    with PtyPair() as pty:
        port = ports.open_serial(pty.path, baud)
        reader = ports.TimedReader(port, baud)
        t0 = time.monotonic() + 0.1
        proc = start_paced_writer(pty.master, times, [chunk] * 3, baud, t0)
        dec, frames = Decoder(baud), []
        for data, t in reader.chunks(until=t0 + 3):
            frames += dec.feed(data, t)
            if len(frames) >= 3:
                break
        proc.join(2)
        port.close()
    assert [f.kind for f in frames] == ["CH"] * 3
    line = 100 * 10 / baud
    due = [t0, t0 + line, t0 + 0.5]  # the second waits for the line to be free
    margin = 0.02  # wide: timing is measured in benchmarks, here only the shape is checked
    for f, d in zip(frames, due, strict=True):
        assert abs(f.t - d) < margin, (f.t - d)


def demo(*args: str) -> subprocess.CompletedProcess:
    # the timeout leaves room for a first run's numba compile of the fusion kernels in the logger
    return subprocess.run([sys.executable, "-m", "tools.cli", "demo", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=400)


def test_demo_runs_the_rig_end_to_end(tmp_path: Path) -> None:
    r = demo("--seconds", "5", "--out", str(tmp_path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.rstrip().endswith("demo: OK")
    for device in ("imu440", "superstar2", "kvh"):
        assert f"log: {device}: answered at" in r.stdout
    assert "checksum errors 0" in r.stdout and "horizontal error against the truth p50" in r.stdout
    with Capture(tmp_path / "drive.mcap") as c:
        assert {d: c.devices[d]["setup"]["state"] for d in ("imu440", "superstar2", "kvh")} == dict.fromkeys(
            ("imu440", "superstar2", "kvh"), "answered")
        frames = list(c.frames())
        nav = c.solutions("kf")
    assert 450 <= sum(isinstance(f, ImuFrame) for f in frames) <= 510  # 5 s at 100 Hz
    assert 45 <= sum(isinstance(f, HeadingFrame) for f in frames) <= 52
    assert 4 <= sum(isinstance(f, GpsFrame) for f in frames) <= 6
    assert len(nav) >= 40  # 20 Hz from the first fix in the recording
    assert (tmp_path / "log.txt").read_text().count("navhil log: wrote") == 1


def test_demo_real_checks_every_packet(tmp_path: Path) -> None:
    r = demo("--real", "--seconds", "4", "--out", str(tmp_path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "received 401/401 packets, 401 bit-exact" in r.stdout
    assert (tmp_path / "imu440.bin").stat().st_size == 401 * 31
