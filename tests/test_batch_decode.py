"""The batch decoders (``drivers/*/batch.py``) give what the streaming decoders give, bit for bit: the
same frames (==, first-byte times included), the same statistics and device counters, on clean traffic,
on the corruptions of ``tests/streamcheck.py``, on pieces of real packets spliced with noise, and on
pure garbage, whether the batch decoder is fed whole or in the streaming decoder's pieces, and as
frames or as the columns convert takes (``feed_columns``, turned back into frames)."""

from __future__ import annotations

import math
import random
from collections.abc import Sequence

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import registry
from drivers.frames import AttitudeFrame, HeadingFrame, ImuDeltaFrame, ImuFrame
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
        elif r < 0.09:  # the other output packets, with their own counter (S2) or none
            s2 = (seq + k) & 0xFFFF
            out.append(imu_encode(ImuDeltaFrame("imu440", "S2", None, (0.01, -0.02, 0.098 * k),
                                                (1e-4, 0.0, -1e-3), 0, s2)))
        elif r < 0.11:
            out.append(imu_encode(AttitudeFrame("imu440", "A2", None, 0.01, -0.02, 1.5, (0.001, 0.0, -0.01),
                                                (0.1, 0.2, -9.8), rate_temperature=(30.0, 31.0, 32.0),
                                                t_dev=123.456 + k, status=3)))
        else:
            seq = 0 if r < 0.12 else (seq + (2 if r < 0.15 else 1)) & 0xFFFF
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


def run(dec: StreamDecoder, data: bytes, cuts: list[int], timed: bool, columns: bool = False
        ) -> tuple[list, StreamDecoder]:
    """Feed ``data`` split at ``cuts``; with ``timed``, each read stamped at its first byte's offset
    at the baud plus a little jitter (the same for both decoders: the same cuts give the same times).
    With ``columns``, through ``feed_columns`` (convert's path): each feed's columns turned back into
    frames, the whole and one frame at a time."""
    frames = []
    prev = 0
    for c in [*sorted(set(cuts)), len(data)]:
        if c <= prev:
            continue
        t = prev * dec._byte_time + 1e-4 * math.sin(prev) + 1000.0 if timed else None
        if columns:
            cols = dec.feed_columns(data[prev:c], t)  # type: ignore[attr-defined]
            whole = cols.as_frames()
            assert repr([cols.frame(j) for j in range(len(cols))]) == repr(whole)
            frames += whole
        else:
            frames += dec.feed(data[prev:c], t)
        prev = c
    frames += dec.finish()
    return frames, dec


def equal(got: list, want: list) -> None:
    """The same frames: == and the same repr (which tells -0.0 from 0.0, and takes a NaN that a
    sentence spelled ``nan`` gives as equal to itself)."""
    assert repr(got) == repr(want)
    if "nan" not in repr(want):
        assert got == want


def same(device: str, data: bytes, cuts: list[int], whole_cuts: list[int] | None = None) -> None:
    """Batch and streaming agree on ``data``: both split at ``cuts`` with times, and (untimed) the
    batch decoder at ``whole_cuts`` (default: fed whole) against the streaming one at ``cuts``; each
    batch run also through ``feed_columns``."""
    want, ds = run(stream(device), data, cuts, True)
    got, db = run(batch(device), data, cuts, True)
    equal(got, want)
    assert db.stats == ds.stats
    assert db.pending == ds.pending == 0
    got, db = run(batch(device), data, cuts, True, columns=True)
    equal(got, want)
    assert db.stats == ds.stats
    want, ds = run(stream(device), data, cuts, False)
    got, db = run(batch(device), data, whole_cuts or [], False)
    equal(got, want)
    assert db.stats == ds.stats
    got, db = run(batch(device), data, whole_cuts or [], False, columns=True)
    equal(got, want)
    assert db.stats == ds.stats


@pytest.mark.parametrize("device", DEVICES)
def test_clean_traffic_same_frames_stats_and_times(device: str) -> None:
    rng = random.Random(3)
    data = b"".join(TRAFFIC[device](rng, 400))
    want, _ = run(stream(device), data, [], True)
    assert len(want) > 100  # the traffic decodes, so the comparison compares something
    same(device, data, rng.sample(range(1, len(data)), 30))


@pytest.mark.parametrize("device", DEVICES)
def test_a_view_the_kernel_call_leaves_behind_does_not_stop_the_next_feed(device: str) -> None:
    """A kernel's arguments can outlive its call (a traceback caught inside a compiler, freed only by the
    cyclic collector, holds them); a bytearray with a live view cannot change size. Seen once in a Dask
    worker as ``BufferError: Existing exports of data``: the decoder must not resize a buffer it viewed."""
    rng = random.Random(5)
    data = b"".join(TRAFFIC[device](rng, 200))
    cuts = sorted(rng.sample(range(1, len(data)), 25))
    want, _ = run(stream(device), data, cuts, True)
    dec = batch(device)
    kept: list = []  # every array the kernel was given, held as the traceback would hold it
    kernel = dec._kernel

    def keeping(arr, *args):  # type: ignore[no-untyped-def]
        kept.append(arr)
        return kernel(arr, *args)

    dec._kernel = keeping  # type: ignore[method-assign]
    got, _ = run(dec, data, cuts, True)
    assert len(kept) > len(cuts)
    equal(got, want)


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
    assert {f.kind for f in frames} >= {"S1", "S2", "A2", "ID", "GF"}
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


# -- the sentence fields the kernels read themselves, in every spelling -----------------------------------
ODD = ["", "1e5", "inf", "nan", "+1", " 1", "1_0", "0x1", "1.", ".5", "-", "1.2.3", "12345678901234567",
       "-0", "-0.0", "00", "5", "-12.5", "1234567890.123456"]


def _odd(rng: random.Random, plain: str, more: Sequence[str] = (), p: float = 0.015) -> str:
    """``plain`` mostly; now and then another spelling or a value out of range."""
    return rng.choice([*ODD, *more]) if rng.random() < p else plain


def _number(rng: random.Random, lo: float, hi: float) -> str:
    text = f"{rng.uniform(lo, hi):.{rng.randrange(0, 9)}f}"
    return _odd(rng, text)


def _angle(rng: random.Random, deg_digits: int, top: int) -> str:
    deg = rng.randrange(top + 1) if rng.random() < 0.97 else rng.choice((top, top + 1, 181))
    minutes = rng.uniform(0.0, 60.0) if rng.random() < 0.97 else rng.choice((59.999999999, 60.0, 60.4))
    d = rng.randrange(0, 9)
    return _odd(rng, f"{deg:0{deg_digits}d}{minutes:0{2 + d + (d > 0)}.{d}f}",
                ("5960.0", "18000.0", "18100.0", "0059.99999999", "9000"))


def _time(rng: random.Random) -> str:
    h = rng.randrange(24) if rng.random() < 0.97 else 24
    m = rng.randrange(60) if rng.random() < 0.97 else 60
    sec = rng.uniform(0, 60) if rng.random() < 0.97 else rng.choice((60.5, 61.0, 61.5))
    return _odd(rng, f"{h:02d}{m:02d}{sec:0{2 + (d := rng.randrange(0, 4)) + (d > 0)}.{d}f}",
                ("12345", "1234", "12a456", "120000.", "000000"))


def _date(rng: random.Random) -> str:
    day, month, yy = rng.randrange(1, 32), rng.randrange(1, 13), rng.randrange(100)
    return _odd(rng, f"{day:02d}{month:02d}{yy:02d}",
                ("230324", "290224", "290223", "310424", "000000", "12345", "1234567", "ab0324", "311279",
                 "010100", "290200", "290296", "001224", "011324"), p=0.1)


def _hemi(rng: random.Random, pos: str, neg: str) -> str:
    return _odd(rng, rng.choice((pos, neg)), ("NN", "n", "E", "N"), p=0.02)


def _int(rng: random.Random, hi: int) -> str:
    return _odd(rng, str(rng.randrange(hi)), ("08", "-1", "1.0", "a", "123456789012345678"))


def random_sentence(rng: random.Random) -> bytes:
    """A GGA or RMC with a checksum that passes, its fields mostly as the receiver prints them, now
    and then spelled otherwise, out of range, missing or too many."""
    if rng.random() < 0.5:
        fields = ["GGA", _time(rng), _angle(rng, 2, 89), _hemi(rng, "N", "S"), _angle(rng, 3, 179),
                  _hemi(rng, "E", "W"), _int(rng, 9), _int(rng, 13), _number(rng, 0, 50),
                  _number(rng, -500, 9000), "M", _number(rng, -100, 100), "M", _odd(rng, "", ("1.5",), 0.2),
                  _odd(rng, "", ("0012", "ab", "1"), 0.2)]
    else:
        fields = ["RMC", _time(rng), _odd(rng, rng.choice("AAAV"), ("AA",)), _angle(rng, 2, 89),
                  _hemi(rng, "N", "S"), _angle(rng, 3, 179), _hemi(rng, "E", "W"), _number(rng, 0, 200),
                  _number(rng, 0, 360), _date(rng), _odd(rng, _number(rng, 0, 30), ("",), 0.3),
                  rng.choice(("E", "W", "W", "", "WW"))]
        faa = rng.choice((None, None, "", "A", "D", "E", "N", "X", "AD"))
        if faa is not None:
            fields.append(faa)
    if rng.random() < 0.03:
        fields = fields[:rng.randrange(1, len(fields))]  # too few fields
    elif rng.random() < 0.03:
        fields += ["", "7"]
    talker = rng.choice(("GP", "GP", "GN", "G1", "gp"))
    return nmea_bytes(talker + ",".join(fields), end=rng.choice((b"\r\n", b"\r\n", b"\n", b"")))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1))
def test_property_gga_rmc_fields_in_any_spelling(seed: int) -> None:
    """GGA and RMC with checksums that pass and fields spelled every way: the kernel's numbers, range
    checks and ``bad_sentence`` counts are those of ``nmea_sentences``, or it leaves the sentence to it."""
    rng = random.Random(seed)
    stream = b"".join(random_sentence(rng) for _ in range(40))
    same("superstar2", stream, rng.sample(range(1, len(stream)), 3))


def test_most_sentences_read_by_the_kernel_and_every_check_met() -> None:
    """Over many such sentences the kernel reads most itself (so the comparison above tests it), and
    every rejection the streaming decoder makes happens among them."""
    rng = random.Random(11)
    stream = b"".join(random_sentence(rng) for _ in range(3000))
    dec = batch("superstar2")
    slow = []
    read = dec._read
    dec._read = lambda buf, i, t: slow.append(i) or read(buf, i, t)  # type: ignore[method-assign]
    frames, _ = run(dec, stream, [], False)
    want, ds = run(stream_decoder := registry.get("superstar2").decoder(), stream, [], False)
    assert isinstance(stream_decoder, StreamDecoder)
    equal(frames, want)
    assert dec.stats == ds.stats
    assert len(slow) < len(frames) / 2
    assert ds.stats.counters["bad_sentence"] > 50


def test_gga_rmc_read_by_the_kernel() -> None:
    """The receiver's own GGA and RMC are read by the kernel, not the streaming reader: its frames."""
    data = b"".join(_mixed_stream(random.Random(2), 30))
    dec = batch("superstar2")
    calls = []
    read = dec._read
    dec._read = lambda buf, i, t: calls.append(bytes(buf[i:i + 6])) or read(buf, i, t)  # type: ignore[method-assign]
    frames, _ = run(dec, data, [], False)
    assert {f.kind for f in frames} >= {"ss2-20", "GGA", "RMC"}
    assert not [c for c in calls if c[3:6] in (b"GGA", b"RMC")]
    same("superstar2", data, [])


@settings(max_examples=200, deadline=None)
@given(heading=st.one_of(st.builds(lambda x: f"{x:05.1f}", st.floats(0, 999.9)),
                         st.sampled_from(["360.0", "360.1", "000.0", "12.5", "1234", "12a.4", "-12.5", ""])),
       talker=st.sampled_from(["HC", "HE", "hc"]), unit=st.sampled_from(["M", "T", "m", ""]))
def test_property_kvh_headings_in_any_spelling(heading: str, talker: str, unit: str) -> None:
    data = nmea_bytes(f"{talker}HDM,{heading},{unit}") + nmea_bytes("HCHDM,123.4,M")
    same("kvh", data, [])
