"""Many topics read in one pass over a capture's chunks (``Capture.prefetch``,
``McapFile.message_columns_each``, as ``navhil convert`` reads a capture) give what reading them one
topic at a time gives, damage told alike; and a chunk's records walked by the kernel
(``mcap_scan._inner_wanted``) give the messages, and the faults, of the record-by-record walk."""

from __future__ import annotations

import random
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.frames import SolutionFrame
from tools.capture.mcap_scan import BadRecord, Message, _inner, _inner_wanted
from tools.capture.reader import Capture, raw_topic
from tools.capture.writer import CaptureWriter

DEVICES = ("imu440", "kvh", "superstar2", "can")


def _write(path: Path, rng: random.Random, chunk_size: int) -> Path:
    with CaptureWriter(path, {"source": "test"}, origin_ns=1_000_000_000, chunk_size=chunk_size) as w:
        t = 0.0
        for i in range(4000):
            t += rng.uniform(0.0005, 0.01)
            when = t - rng.uniform(0, 2) if rng.random() < 0.03 else t
            t_read = None if rng.random() < 0.2 else when + rng.uniform(0, 0.002)
            data = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 30)))
            w.raw(rng.choice(DEVICES), when, data, t_read)
            if i % 10 == 0:
                w.solution(SolutionFrame("truth", "truth", when, 0.8 + rng.uniform(0, 1e-4), 0.2, 100.0,
                                         (1.0, 2.0, 0.0), 0.01, -0.02, rng.uniform(0, 6)))
    return path


def _read(path: Path, prefetch: bool) -> tuple[dict, bytes, list[str]]:
    told: list[str] = []
    with Capture(path, warn=told.append) as c:
        topics = [raw_topic(d) for d in c.raw_devices()] + ["/truth/fix", "/truth/pose"]
        if prefetch:
            c.prefetch(topics)
        reads = {d: list(c.reads(d)) for d in c.raw_devices()}
        solutions = c.solutions("truth").tobytes()
        return reads, solutions, told


@pytest.mark.parametrize("damage", ["whole", "damaged", "cut"])
@pytest.mark.parametrize("chunk_size", [1 << 20, 3000])
def test_prefetched_topics_are_read_one_at_a_time(tmp_path, damage, chunk_size):
    path = _write(tmp_path / "c.mcap", random.Random(chunk_size), chunk_size)
    data = bytearray(path.read_bytes())
    if damage == "damaged":
        with Capture(path) as c:
            chunks = sorted(c._mcap.chunks, key=lambda r: r.offset)
        for ref in chunks[1::7]:
            data[ref.offset + ref.length - 8] ^= 0x10
    elif damage == "cut":
        data = data[: len(data) * 2 // 3]
    path.write_bytes(bytes(data))
    reads, solutions, told = _read(path, prefetch=True)
    assert (reads, solutions) == _read(path, prefetch=False)[:2]
    assert sorted(told) == sorted(_read(path, prefetch=False)[2])
    assert sum(map(len, reads.values())) > 1000
    if damage == "damaged":
        assert told, "the damaged chunks are told"


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _message(channel: int, log: int, pub: int, data: bytes) -> bytes:
    return _record(0x05, struct.pack("<HIQQ", channel, 7, log, pub) + data)


def _string(s: bytes) -> bytes:
    return struct.pack("<I", len(s)) + s


RECORD = st.one_of(
    st.builds(_message, st.integers(0, 5), st.integers(0, 2**64 - 1), st.integers(0, 2**64 - 1),
              st.binary(max_size=20)),
    st.builds(lambda sid, name: _record(0x03, struct.pack("<H", sid) + _string(name) + _string(b"protobuf")
                                        + struct.pack("<I", 0)), st.integers(0, 9), st.binary(max_size=8)),
    st.builds(lambda cid, topic: _record(0x04, struct.pack("<HH", cid, 0) + _string(topic) + _string(b"json")
                                         + struct.pack("<I", 0)), st.integers(0, 9), st.binary(max_size=8)),
    st.builds(_record, st.integers(0, 0x20), st.binary(max_size=30)),
    st.binary(max_size=12))


@settings(max_examples=400, deadline=None)
@given(records=st.lists(RECORD, max_size=12), wanted=st.frozensets(st.integers(0, 6), max_size=4),
       cut=st.integers(0, 40))
def test_property_kernel_walk_is_the_record_walk(records: list[bytes], wanted: frozenset[int],
                                                 cut: int) -> None:
    blob = b"".join(records)
    blob = blob[: max(0, len(blob) - cut)] if cut > 30 else blob
    try:
        want = [(m.channel_id, m.log_time, m.publish_time, m.data) for m in _inner(blob)
                if type(m) is Message and m.channel_id in wanted]
    except (BadRecord, struct.error, UnicodeDecodeError) as e:
        with pytest.raises(type(e)) as got:
            _inner_wanted(blob, wanted)
        assert str(got.value) == str(e)
        return
    p = _inner_wanted(blob, wanted)
    got = [(c, lo, pu, blob[a:b]) for c, lo, pu, a, b in zip(
        p.chans.tolist(), p.logs.tolist(), p.pubs.tolist(), p.starts.tolist(), p.ends.tolist(), strict=True)]
    assert got == want
