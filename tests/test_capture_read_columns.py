"""A raw channel read in bulk (``McapFile.message_columns``, behind ``Capture.reads`` and ``Capture.raw``)
gives the reads the message-by-message merge gives, in the same order: channels interleaved in chunks,
chunks of one channel, chunks whose times overlap (written out of order), ties in log time, a file cut
short (no summary: walked), damaged chunks (skipped and told the same way)."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from tools.capture.reader import Capture, raw_topic
from tools.capture.writer import CaptureWriter

DEVICES = ("imu440", "kvh", "superstar2")


def _write(path: Path, rng: random.Random, *, shuffle: float = 0.0, alone: bool = False,
           ties: bool = False, n: int = 3000, chunk_size: int = 1 << 20) -> Path:
    w = CaptureWriter(path, {"source": "test"}, origin_ns=1_000_000_000, chunk_size=chunk_size)
    t = 0.0
    for i in range(n):
        t += 0.0 if ties and rng.random() < 0.3 else rng.uniform(0.0005, 0.01)
        device = DEVICES[0] if alone and i < n // 2 else rng.choice(DEVICES)
        when = t - rng.uniform(0, 3) if rng.random() < shuffle else t  # some reads stamped earlier
        if ties:  # on a millisecond grid: equal log times across chunks too, where the chunk's offset
            when = round(when, 3)  # decides (a later chunk may start earlier)
        t_read = None if rng.random() < 0.2 else when + rng.uniform(0, 0.002)
        w.raw(device, when, bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 40))), t_read)
    w.close()
    return path


def _by_messages(c: Capture, device: str) -> list[tuple[float, float | None, bytes]]:
    out = []
    for _, m in c._messages([raw_topic(device)]):
        out.append((c.t(m.log_time), c.t(m.publish_time) if m.publish_time != m.log_time else None, m.data))
    return out


def _check(path: Path) -> list[str]:
    told_bulk: list[str] = []
    told_merge: list[str] = []
    with Capture(path, warn=told_bulk.append) as bulk, Capture(path, warn=told_merge.append) as merge:
        for d in bulk.raw_devices():
            want = _by_messages(merge, d)
            assert list(bulk.reads(d)) == want, d
            assert list(bulk.raw(d)) == [(t, data) for t, _, data in want], d
        assert bulk.damage() == merge.damage()
    assert told_bulk == told_merge
    return told_bulk


@pytest.mark.parametrize("kind", ["interleaved", "alone", "shuffled", "ties", "small-chunks"])
def test_bulk_reads_are_the_merges_reads(tmp_path, kind):
    rng = random.Random(kind)
    opts = {"interleaved": {}, "alone": {"alone": True}, "shuffled": {"shuffle": 0.05},
            "ties": {"ties": True}, "small-chunks": {"chunk_size": 2000, "ties": True, "shuffle": 0.05}}[kind]
    _check(_write(tmp_path / "c.mcap", rng, **opts))


@pytest.mark.parametrize("shuffle", [0.0, 0.05])
def test_bulk_reads_of_a_file_cut_short_or_damaged(tmp_path, shuffle):
    whole = _write(tmp_path / "c.mcap", random.Random(3), shuffle=shuffle, n=6000, chunk_size=4000)
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    _check(cut)
    with Capture(whole) as c:
        chunks = sorted(c._mcap.chunks, key=lambda r: r.offset)
    bad = bytearray(data)
    for ref in (chunks[len(chunks) // 3], chunks[len(chunks) // 2]):  # in its compressed records
        bad[ref.offset + ref.length - 8] ^= 0x10
    damaged = tmp_path / "bad.mcap"
    damaged.write_bytes(bytes(bad))
    assert _check(damaged), "the damaged chunk is told"



def test_ties_between_chunks_whose_starts_and_offsets_disagree(tmp_path):
    """Messages written in random order on a coarse time grid, a few to a chunk (the ``mcap`` package's
    writer, which keeps them as given): later chunks that start earlier, and equal log times across
    chunks, which the merge orders by the chunk's place in the file."""
    from mcap.writer import CompressionType, Writer

    rng = random.Random(11)
    path = tmp_path / "ties.mcap"
    with path.open("wb") as f:
        w = Writer(f, chunk_size=120, compression=CompressionType.ZSTD)
        w.start()
        w.add_metadata("navhil", {"origin_ns": "0", "source": '"test"', "devices": "{}"})
        ids = {d: w.register_channel(raw_topic(d), "application/octet-stream", 0, {"device": d})
               for d in DEVICES[:2]}
        for i in range(2000):
            log = rng.randrange(60) * 500_000_000
            w.add_message(ids[rng.choice(DEVICES[:2])], log, i.to_bytes(4, "little"),
                          log + rng.choice((0, 1000)), sequence=i)
        w.finish()
    _check(path)


def _solutions_by_merge(path: Path, kind: str):
    """``Capture.solutions`` through the per-message merge (the bulk columns declined)."""
    with Capture(path, warn=lambda _: None) as c:
        c._columns = lambda topic: None  # the one-file shortcut off: the merge path, as for a split drive
        return c.solutions(kind)


@pytest.mark.parametrize("damaged", [False, True])
def test_solutions_in_bulk_are_the_merges(tmp_path, damaged):
    """Truth and fused solutions, some stamped earlier than the one before and some at the same time
    (the later message wins), in small chunks, whole and with damaged chunks."""
    import numpy as np

    from drivers.frames import SolutionFrame

    rng = random.Random(21)
    path = tmp_path / "s.mcap"
    with CaptureWriter(path, {"source": "test"}, chunk_size=1500) as w:
        t = 0.0
        for _ in range(3000):
            t += rng.choice((0.0, 0.1, 0.1, 0.1))
            when = t - rng.uniform(0, 2) if rng.random() < 0.05 else t
            for device, kind in (("truth", "truth"), ("navhil", "kf")):
                w.solution(SolutionFrame(device, kind, when, 0.8 + rng.uniform(0, 1e-4), 0.2, 100.0,
                                         (1.0, 2.0, 0.0), rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1),
                                         rng.uniform(0, 6)))
    if damaged:
        with Capture(path) as c:
            chunks = sorted(c._mcap.chunks, key=lambda r: r.offset)
        bad = bytearray(path.read_bytes())
        for ref in chunks[5::40]:
            bad[ref.offset + ref.length - 8] ^= 0x10
        path.write_bytes(bytes(bad))
    for kind in ("truth", "kf"):
        with Capture(path, warn=lambda _: None) as c:
            got = c.solutions(kind)
        want = _solutions_by_merge(path, kind)
        assert len(got) == len(want) > 1000
        assert got.tobytes() == want.tobytes()  # NaN where NaN, every bit
        assert np.all(np.diff(got["t"]) > 0)
