"""A capture's raw reads written through the batch decoders many at once (``CaptureWriter.raw_through``
with a batch decoder, what ``navhil convert`` does with a capture or a ``timestamp,hex`` dump) give the
same file, byte for byte, as the live path: ``CaptureWriter.read`` of each read in turn through the
streaming decoder. And a ``timestamp,hex`` dump whose first 64 KiB end inside a line converts."""

from __future__ import annotations

import random
import subprocess
import sys
from pathlib import Path

import pytest

from drivers import registry
from drivers.frames import ImuFrame
from tests.streamcheck import corrupt
from tests.test_batch_decode import DEVICES, TRAFFIC
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter

ROOT = Path(__file__).resolve().parent.parent


def messy_reads(device: str, seed: int) -> list[tuple[float, float | None, bytes]]:
    """The device's traffic, corrupted, with garbage, cut into reads of every size (some empty), each
    with a first-byte time and a delivery time that is sometimes unknown, at the first byte, or late."""
    rng = random.Random(seed)
    data, _ = corrupt(TRAFFIC[device](rng, 600), rng, 0.3)
    data += bytes(rng.getrandbits(8) for _ in range(500))
    byte_time = 10.0 / registry.get(device).baud
    out: list[tuple[float, float | None, bytes]] = []
    i = 0
    t = 5.0
    while i < len(data):
        n = rng.choice((0, 1, 2, 5, 17, 46, 77, 300, 1000))
        t += rng.uniform(0.0, 3.0) * max(n, 1) * byte_time
        r = rng.random()
        t_read = None if r < 0.3 else t if r < 0.4 else t + n * byte_time * rng.uniform(0.0, 2.0)
        out.append((t, t_read, data[i:i + n]))
        i += n
    return out


def written(path: Path, device: str, reads: list[tuple[float, float | None, bytes]], batch: bool) -> bytes:
    dev = registry.get(device)
    with CaptureWriter(path, {"devices": {device: {"baud": dev.baud}}}) as w:
        if batch:
            w.raw_through(device, dev.batch_decoder(), reads)
        else:  # the live logger's step, read by read
            dec = dev.decoder()
            for t, t_read, data in reads:
                w.read(device, dec, t, data, t_read)
            w.finish_decoder(dec)
    return path.read_bytes()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_reads_through_the_batch_decoder_write_the_same_file(tmp_path: Path, device: str, seed: int) -> None:
    reads = messy_reads(device, seed)
    live = written(tmp_path / "live.mcap", device, reads, batch=False)
    with Capture(tmp_path / "live.mcap") as c:
        decoded = {t: n for t, (_, n) in c.topics().items() if not t.endswith("/raw")}
    assert sum(decoded.values()) > 50  # frames came out of it: the comparison compares something
    assert written(tmp_path / "batch.mcap", device, reads, batch=True) == live


def test_reads_many_at_once_in_several_groups(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Groups of reads that end anywhere (a packet cut between two groups) change nothing."""
    from tools.capture import writer

    reads = messy_reads("imu440", 9) + messy_reads("imu440", 10)
    live = written(tmp_path / "live.mcap", "imu440", reads, batch=False)
    monkeypatch.setattr(writer, "READS_AT_ONCE", 997)
    assert written(tmp_path / "batch.mcap", "imu440", reads, batch=True) == live


def test_timed_dump_whose_head_ends_inside_a_line(tmp_path: Path) -> None:
    """The device guess reads the first 64 KiB: a line cut there in the middle of a byte's two hex
    digits is left out of the guess, not a traceback."""
    packet = registry.get("imu440").encode

    lines = ["timestamp,hex"]
    for k in range(3000):
        f = ImuFrame("imu440", "S1", None, (0.1, 0.2, 9.8), (0.01, 0.0, -0.01), 30.0, (30.0, 30.0, 30.0),
                     None, 0, k)
        lines.append(f"{1.7e9 + k * 0.01:.6f},{packet(f).hex()}")
    body = "\n".join(lines) + "\n"
    for pad in range(2, 200):  # a comment line first, as long as makes the head end inside a byte's digits
        text = "#" + "x" * (pad - 2) + "\n" + body
        cut_line = text.encode()[:65536].rsplit(b"\n", 1)[1]
        if b"," in cut_line and len(cut_line.split(b",", 1)[1]) % 2:
            break
    else:
        raise AssertionError("no padding cuts a line after an odd number of hex digits")
    dump = tmp_path / "imu.txt"
    dump.write_text(text)
    out = tmp_path / "out.mcap"
    run = subprocess.run([sys.executable, "-m", "tools.cli", "convert", str(dump), "-o", str(out)],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert run.returncode == 0, run.stderr
    with Capture(out) as c:
        assert c.topics()["/imu"][1] == 3000


def _columns_written(path: Path, device: str, reads: list[tuple[float, float | None, bytes]]) -> bytes:
    import numpy as np

    dev = registry.get(device)
    with CaptureWriter(path, {"devices": {device: {"baud": dev.baud}}}) as w:
        w.raw_columns_through(device, dev.batch_decoder(), np.array([r[0] for r in reads]),
                              np.array([np.nan if r[1] is None else r[1] for r in reads]),
                              [r[2] for r in reads])
    return path.read_bytes()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("at_once", [None, 997, 1])
def test_reads_as_columns_write_the_same_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, device: str,
                                              at_once: int | None) -> None:
    """``raw_columns_through`` (a capture's reads as columns, as convert reads them) writes the live
    path's file, in one group or in groups that end anywhere."""
    from tools.capture import writer

    reads = messy_reads(device, 4) + messy_reads(device, 5)
    live = written(tmp_path / "live.mcap", device, reads, batch=False)
    if at_once is not None:
        monkeypatch.setattr(writer, "READS_AT_ONCE", at_once)
    assert _columns_written(tmp_path / "columns.mcap", device, reads) == live


def test_read_columns_are_the_reads_shifted(tmp_path: Path) -> None:
    reads = messy_reads("kvh", 6)
    written(tmp_path / "c.mcap", "kvh", reads, batch=False)
    with Capture(tmp_path / "c.mcap") as c:
        want = [(t + 2.5, None if tr is None else tr + 2.5, d) for t, tr, d in c.reads("kvh")]
    with Capture(tmp_path / "c.mcap") as c:
        t, t_read, datas = c.read_columns("kvh", 2.5)
    got = [(a, None if b != b else b, d) for a, b, d in zip(t.tolist(), t_read.tolist(), datas, strict=True)]
    assert got == want
    assert any(r[1] is None for r in want) and any(r[1] is not None for r in want)
