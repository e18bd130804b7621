"""The batch decoders (``drivers/*/batch.py``) give what the streaming decoders give, bit for bit: the
same frames (==, first-byte times included), the same statistics and device counters, on clean traffic,
on the corruptions of ``tests/streamcheck.py``, on pieces of real packets spliced with noise, and on
pure garbage, whether the batch decoder is fed whole or in the streaming decoder's pieces."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import registry
from drivers.frames import HeadingFrame, ImuFrame
from drivers.imu440 import crc16
from drivers.imu440 import encode as imu_encode
from drivers.imu440 import packet as imu_packet
from drivers.stream import StreamDecoder
from tests.streamcheck import corrupt
from tests.test_fuzz_decoders import PIECES
from tests.test_kvh import device_packets as kvh_packets
from tests.test_kvh import nmea_bytes
from tests.test_superstar2 import _mixed_stream

DEVICES = ("imu440", "superstar2", "kvh")


def unknown_imu_packet(kind: bytes, payload: bytes) -> bytes:
    """A well-framed packet of a type no table knows."""
    body = kind + bytes([len(payload)]) + payload
    return b"UU" + body + crc16(body).to_bytes(2, "big")


def imu_packets(rng: random.Random, n: int) -> list[bytes]:
    """S1 at 100 Hz with a lost packet, a wrap and a restart of the counter now and then, and the
    replies a unit gives between them."""
    out = []
    seq = rng.randrange(1 << 16)
    for k in range(n):
        r = rng.random()
        if r < 0.03:
            out.append(imu_packet("ID", b"\x00\x01\x02\x03IMU440CA-200\x00"))
        elif r < 0.05:
            out.append(imu_packet("GF", bytes([2, 0, 1, 0, 1, 0, 3, 0x53, 0x31])))
        elif r < 0.06:
            out.append(unknown_imu_packet(b"ZZ", b"\x01\x02"))
        else:
            seq = 0 if r < 0.07 else (seq + (2 if r < 0.1 else 1)) & 0xFFFF
            out.append(imu_encode(ImuFrame("imu440", "S1", None, (rng.gauss(0, 1), 0.1 * k, -9.8),
                                           (rng.gauss(0, 0.05), 0.0, -0.01 * k), 35.0 + 0.01 * k,
                                           (35.0, 34.5, 36.0), None, rng.choice((0, 0, 1)), seq)))
    return out


def kvh_traffic(rng: random.Random, n: int) -> list[bytes]:
    """Headings in the compass's own spelling mostly, the others now and then, and a few odd lines."""
    out = [p for p in kvh_packets(rng, n) if p != b">"]
    for _ in range(n):
        out.insert(rng.randrange(len(out) + 1), nmea_bytes(f"HCHDM,{rng.randrange(3601) / 10:05.1f},M"))
    out += [nmea_bytes("HCHDM,361.0,M"), nmea_bytes("GPGGA,1,2"), nmea_bytes("HCHDM,12.5,M"),
            b"%123.4\r\n", b"=r,600\r", nmea_bytes("HCHDM,123.4,M", end=b"")]
    rng.shuffle(out)
    return out


TRAFFIC = {"imu440": imu_packets, "superstar2": lambda rng, n: _mixed_stream(rng, n // 4 + 1),
           "kvh": kvh_traffic}


def batch(device: str) -> StreamDecoder:
    return registry.get(device).batch_decoder()


def stream(device: str) -> StreamDecoder:
    return registry.get(device).decoder()


def run(dec: StreamDecoder, data: bytes, cuts: list[int], timed: bool) -> tuple[list, StreamDecoder]:
    """Feed ``data`` split at ``cuts``; with ``timed``, each read stamped at its first byte's offset
    at the baud plus a little jitter (the same for both decoders: the same cuts give the same times)."""
    frames = []
    prev = 0
    for c in [*sorted(set(cuts)), len(data)]:
        if c <= prev:
            continue
        t = prev * dec._byte_time + 1e-4 * math.sin(prev) + 1000.0 if timed else None
        frames += dec.feed(data[prev:c], t)
        prev = c
    frames += dec.finish()
    return frames, dec


def same(device: str, data: bytes, cuts: list[int], whole_cuts: list[int] | None = None) -> None:
    """Batch and streaming agree on ``data``: both split at ``cuts`` with times, and (untimed) the
    batch decoder at ``whole_cuts`` (default: fed whole) against the streaming one at ``cuts``."""
    want, ds = run(stream(device), data, cuts, True)
    got, db = run(batch(device), data, cuts, True)
    assert got == want
    assert db.stats == ds.stats
    assert db.pending == ds.pending == 0
    want, ds = run(stream(device), data, cuts, False)
    got, db = run(batch(device), data, whole_cuts or [], False)
    assert got == want
    assert db.stats == ds.stats


@pytest.mark.parametrize("device", DEVICES)
def test_clean_traffic_same_frames_stats_and_times(device: str) -> None:
    rng = random.Random(3)
    data = b"".join(TRAFFIC[device](rng, 400))
    want, _ = run(stream(device), data, [], True)
    assert len(want) > 100  # the traffic decodes, so the comparison compares something
    same(device, data, rng.sample(range(1, len(data)), 30))


@pytest.mark.parametrize("device", DEVICES)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), rate=st.floats(0.05, 1.0), n_cuts=st.integers(0, 40))
def test_property_corrupted_streams(device: str, seed: int, rate: float, n_cuts: int) -> None:
    rng = random.Random(seed)
    data, _ = corrupt(TRAFFIC[device](rng, 120), rng, rate)
    cuts = rng.sample(range(1, len(data)), min(n_cuts, len(data) - 1))
    same(device, data, cuts, rng.sample(range(1, len(data)), min(3, len(data) - 1)))


STREAMS = st.lists(st.sampled_from(PIECES).flatmap(
    lambda p: st.tuples(st.integers(0, len(p)), st.integers(0, len(p))).map(lambda ab: p[min(ab):max(ab)]))
    | st.binary(max_size=12), max_size=40).map(b"".join)


@pytest.mark.parametrize("device", DEVICES)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=STREAMS, cut_seed=st.integers(0, 1000))
def test_property_spliced_pieces(device: str, data: bytes, cut_seed: int) -> None:
    rng = random.Random(cut_seed)
    cuts = rng.sample(range(1, len(data)), min(5, len(data) - 1)) if len(data) > 1 else []
    same(device, data, cuts)


@pytest.mark.parametrize("device", DEVICES)
@settings(max_examples=40, deadline=None)
@given(data=st.binary(min_size=0, max_size=3000))
def test_property_garbage(device: str, data: bytes) -> None:
    same(device, data, [len(data) // 3, len(data) // 2])


@pytest.mark.parametrize("device", DEVICES)
def test_false_start_claiming_real_packets(device: str) -> None:
    """A start whose claimed length covers real packets: both drop one byte and find them, also when
    the false start is the last thing in the input (the end-of-stream rule of ``finish``)."""
    rng = random.Random(5)
    real = b"".join(TRAFFIC[device](rng, 20))
    for false in (b"UU\x53\x31\xff", b"\x01\x14\xeb\x47", b"$HCHDM,1"):
        same(device, false + real, [])
        same(device, real + false + real[:40], [len(real) + 2])


def test_imu_counters_and_replies_go_through_the_streaming_reader() -> None:
    """The kernel keeps the S1 counter across a reply it leaves to the streaming reader."""
    rng = random.Random(9)
    data = b"".join(imu_packets(rng, 3000))
    frames, dec = run(batch("imu440"), data, [], False)
    counters = dec.stats.counters
    assert counters["packets_lost"] > 0 and counters["counter_resets"] > 0
    assert {f.kind for f in frames} >= {"S1", "ID", "GF"}
    same("imu440", data, [])


def test_kvh_unusual_spellings_are_the_streaming_decoders() -> None:
    data = b"".join([nmea_bytes("HCHDM,12.5,M"), nmea_bytes("HCHDT,7,T,"), nmea_bytes("HEHDM,123.4,M"),
                     nmea_bytes("HCHDM,360.1,M"), nmea_bytes("HCHDM,360.0,M")])
    frames, dec = run(batch("kvh"), data, [], False)
    assert [f.extra for f in frames] == [{"heading_spelling": (2, 1)},
                                        {"fields": 3, "heading_spelling": (1, 0)}, {"talker": "HE"}, {}]
    assert dec.stats.counters == {"bad_fields": 1}
    same("kvh", data, [])
    assert isinstance(frames[-1], HeadingFrame) and frames[-1].heading == math.radians(360.0)
