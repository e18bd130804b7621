"""A capture whose ``/can/raw`` holds text that is no CAN frame (a damaged or foreign writer's) converts
through the real command line: every message of the raw channel kept byte for byte, the unreadable ones
counted in the decoder's statistics, the good frames around them decoded as before, no traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from drivers.frames import ImuFrame
from drivers.j1939.codec import imu_messages
from tools.capture.codecs import can_text
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter

BAD = [b"hello", b"\xff\xfe#00", b"18F02A80#GG", b"18F02A80#0", b"#", b"", b"FCF02A80#0011223344556677",
       b"3FFFFFFFF#00"]  # not ASCII, not hex, odd digits, empty, ids beyond 29 bits (one a known PGN's)


def test_unreadable_can_text_is_kept_and_counted(tmp_path: Path) -> None:
    src, out = tmp_path / "in.mcap", tmp_path / "out.mcap"
    good = []
    with CaptureWriter(src, {"source": "test", "devices": {"can": {}}}) as w:
        for k in range(20):
            f = ImuFrame("imu440", "S1", k * 0.01, (0.1, 0.2, 9.8), (0.01, 0.02, 0.03))
            for m in imu_messages(f, source=0x80):
                w.raw("can", k * 0.01 + len(good) * 1e-5, can_text(m))
                good.append(can_text(m))
            if k < len(BAD):
                w.raw("can", k * 0.01 + 0.004, BAD[k])
    with Capture(src) as c:
        want = list(c.raw("can"))
    run = subprocess.run([sys.executable, "-m", "tools.cli", "convert", str(src), "-o", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "Traceback" not in run.stderr
    with Capture(out) as c:
        assert list(c.raw("can")) == want  # every message, byte for byte, at its time
        stats = c.records("navhil.convert")[0]["inputs"][0]["decoders"]["can"]
        assert stats["unreadable_text"] == len(BAD)
        imu = [f for f in c.frames() if type(f) is ImuFrame]
    assert len(imu) == 20  # every ARI + ACCS pair joined, the bad text between them notwithstanding
