"""``feed_reads`` (many reads at once, each with its own first-byte and delivery time) gives what the
streaming decoder gives fed one read at a time, bit for bit: the same frames (first-byte times
included), each completed by the same read, the same statistics and the same bytes held at the end,
over random read splits, corruptions, spliced pieces of real packets and garbage, fed in one call or
in several."""

from __future__ import annotations

import importlib
import itertools
import math
import random

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import registry
from tests.streamcheck import corrupt
from tests.test_batch_decode import DEVICES, STREAMS, TRAFFIC, equal


def reads_of(data: bytes, rng: random.Random, n_cuts: int, baud: int) -> list[tuple[float, float, bytes]]:
    """``data`` split at random into reads (some empty), each with a first-byte time and a delivery
    time that is sometimes unknown (NaN), sometimes at the first byte, sometimes late."""
    cuts = sorted(rng.choices(range(0, len(data) + 1), k=min(n_cuts, len(data) + 1)))
    out = []
    prev = 0
    for c in [*cuts, len(data)]:
        t = 100.0 + prev * 10.0 / baud + 1e-4 * math.sin(prev)
        r = rng.random()
        t_end = math.nan if r < 0.3 else t if r < 0.45 else t + (c - prev) * rng.uniform(0, 2) * 10 / baud
        out.append((t, t_end, data[prev:c]))
        prev = c
    return out


def streaming(device: str, reads: list[tuple[float, float, bytes]]) -> tuple[list, list[int], object]:
    """The streaming decoder fed read by read: all frames, the count after each read, the decoder."""
    dec = registry.get(device).decoder()
    frames: list = []
    done = []
    for t, t_end, data in reads:
        frames += dec.feed(data, t, None if math.isnan(t_end) else t_end)
        done.append(len(frames))
    return frames, done, dec


def batched(device: str, reads: list[tuple[float, float, bytes]], groups: int
            ) -> tuple[list, list[int], object]:
    """The batch decoder fed the same reads through ``feed_reads``, in ``groups`` calls."""
    dec = registry.get(device).batch_decoder()
    frames: list = []
    done: list[int] = []
    bounds = sorted({0, len(reads), *random.Random(groups).sample(range(len(reads) + 1),
                                                                  min(groups, len(reads) + 1))})
    for a, b in itertools.pairwise(bounds):
        group = reads[a:b]
        ends = np.cumsum([len(d) for _, _, d in group], dtype=np.int64)
        cols, got = dec.feed_reads(b"".join(d for _, _, d in group), ends,
                                   np.array([t for t, _, _ in group]), np.array([te for _, te, _ in group]))
        assert len(got) == len(group)
        done += (got + len(frames)).tolist()
        frames += cols.as_frames()
    return frames, done, dec


def same(device: str, reads: list[tuple[float, float, bytes]], groups: int = 1) -> None:
    want, want_done, ds = streaming(device, reads)
    got, got_done, db = batched(device, reads, groups)
    equal(got, want)
    assert got_done == want_done  # each frame completed by the same read
    assert db.stats == ds.stats  # type: ignore[attr-defined]
    assert bytes(db._buf) == bytes(ds._buf)  # type: ignore[attr-defined]
    assert db.pending_since == ds.pending_since  # type: ignore[attr-defined]
    equal(db.finish(), ds.finish())  # type: ignore[attr-defined]
    assert db.stats == ds.stats  # type: ignore[attr-defined]


@pytest.mark.parametrize("device", DEVICES)
def test_clean_traffic_in_reads(device: str) -> None:
    rng = random.Random(11)
    data = b"".join(TRAFFIC[device](rng, 400))
    reads = reads_of(data, rng, 300, registry.get(device).baud)
    want, _, _ = streaming(device, reads)
    assert len(want) > 100  # the traffic decodes: the comparison compares something
    same(device, reads)
    same(device, reads, groups=7)


@pytest.mark.parametrize("device", DEVICES)
def test_one_read_a_packet_and_byte_by_byte(device: str) -> None:
    rng = random.Random(12)
    packets = TRAFFIC[device](rng, 150)
    baud = registry.get(device).baud
    one_each = [(100.0 + k * 0.01, math.nan if k % 3 else 100.0 + k * 0.01 + 1e-3, p)
                for k, p in enumerate(packets)]
    same(device, one_each)
    data = b"".join(packets)[:3000]
    same(device, [(100.0 + k * 10 / baud, math.nan, data[k:k + 1]) for k in range(len(data))], groups=5)


@pytest.mark.parametrize("device", DEVICES)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), rate=st.floats(0.05, 1.0), n_cuts=st.integers(0, 200),
       groups=st.integers(1, 6))
def test_property_corrupted_streams_in_reads(device: str, seed: int, rate: float, n_cuts: int,
                                            groups: int) -> None:
    rng = random.Random(seed)
    data, _ = corrupt(TRAFFIC[device](rng, 120), rng, rate)
    same(device, reads_of(data, rng, n_cuts, registry.get(device).baud), groups)


@pytest.mark.parametrize("device", DEVICES)
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=STREAMS, seed=st.integers(0, 1000), n_cuts=st.integers(0, 30))
def test_property_spliced_pieces_in_reads(device: str, data: bytes, seed: int, n_cuts: int) -> None:
    rng = random.Random(seed)
    same(device, reads_of(data, rng, n_cuts, registry.get(device).baud), 1 + seed % 3)


@pytest.mark.parametrize("device", DEVICES)
@settings(max_examples=30, deadline=None)
@given(data=st.binary(min_size=0, max_size=3000), seed=st.integers(0, 1000))
def test_property_garbage_in_reads(device: str, data: bytes, seed: int) -> None:
    rng = random.Random(seed)
    same(device, reads_of(data, rng, rng.randrange(60), registry.get(device).baud), 1 + seed % 4)


@pytest.mark.parametrize("device", DEVICES)
def test_options_no_kernel_covers_go_read_by_read(device: str) -> None:
    """A decoder whose options the kernel does not cover (the KVH's replies, the IMU's bare ping) still
    gives the streaming result through ``feed_reads``."""
    options = {"imu440": {"bare_ping": True}, "kvh": {"replies": True}, "superstar2": {}}[device]
    rng = random.Random(13)
    data, _ = corrupt(TRAFFIC[device](rng, 100), rng, 0.3)
    baud = registry.get(device).baud
    reads = reads_of(data, rng, 80, baud)
    dec = importlib.import_module(f"drivers.{device}.batch").Decoder(baud, **options)
    ds = importlib.import_module(f"drivers.{device}.codec").Decoder(baud, **options)
    want: list = []
    want_done = []
    for t, t_end, d in reads:
        want += ds.feed(d, t, None if math.isnan(t_end) else t_end)
        want_done.append(len(want))
    ends = np.cumsum([len(d) for _, _, d in reads], dtype=np.int64)
    cols, done = dec.feed_reads(b"".join(d for _, _, d in reads), ends, np.array([t for t, _, _ in reads]),
                                np.array([te for _, te, _ in reads]))
    equal(cols.as_frames(), want)
    assert done.tolist() == want_done
    assert dec.stats == ds.stats
