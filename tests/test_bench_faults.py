"""``hil.faults``: each fault changes only its span, the way the fault it models would, and the same seed
gives the same faults. GPS outages are checked by decoding the re-encoded epochs with the drivers."""

from __future__ import annotations

import random

import can
import pytest

from drivers import superstar2
from drivers.frames import NO_FIX, GpsFrame
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from hil import faults
from hil.timing import decode

SCENARIO = scenario_from_dict({
    "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
    "segments": [{"kind": "standstill", "duration": 1}, {"kind": "accelerate", "speed": 5.0},
                 {"kind": "cruise", "duration": 5}]})


@pytest.fixture(scope="module")
def streams() -> dict:
    return drive(SCENARIO, seed=2, duration=4.0).streams


def outside_same(before: list, after: list, a: float, b: float) -> bool:
    return [x for x in before if not a <= x[0] < b] == [x for x in after if not a <= x[0] < b]


def test_silence_removes_the_span_only(streams: dict) -> None:
    s = streams["imu440"]
    out = faults.silence(s, 1.0, 2.0)
    assert not [t for t, _ in out if 1.0 <= t < 2.0]
    assert outside_same(s, out, 1.0, 2.0) and len(s) - len(out) == 100


def test_corrupt_flips_bits_at_the_rate_reproducibly(streams: dict) -> None:
    s = streams["imu440"]
    out = faults.corrupt(s, 1.0, 3.0, 0.01, random.Random(5))
    assert out == faults.corrupt(s, 1.0, 3.0, 0.01, random.Random(5))
    assert outside_same(s, out, 1.0, 3.0)
    flips = sum(bin(x ^ y).count("1") for (_, p), (_, q) in zip(s, out, strict=True)
                for x, y in zip(p, q, strict=True))
    n = sum(len(p) for t, p in s if 1.0 <= t < 3.0)
    assert 0.5 * 0.01 * n < flips < 1.5 * 0.01 * n  # one bit a hit byte
    assert len(decode("imu440", out, 115200)) < len(decode("imu440", s, 115200))  # the CRC catches them


def test_garbage_truncate_delay_and_clock(streams: dict) -> None:
    s = streams["kvh"]
    g = faults.garbage(s, 1.0, 2.0, random.Random(1), every=0.25, length=10)
    assert len(g) == len(s) + 4 and [t for t, _ in g] == sorted(t for t, _ in g)
    tr = faults.truncate(s, 1.0, 2.0, random.Random(1))
    cut = [(p, q) for (_, p), (_, q) in zip(s, tr, strict=True) if p != q]
    assert len(cut) == 10 and all(0 < len(q) < len(p) and p.startswith(q) for p, q in cut)
    d = faults.delay(s, 1.0, 2.0, random.Random(1), latency=0.05, jitter=0.01)
    moved = [(a, b) for (a, _), (b, _) in zip(s, d, strict=True) if a != b]
    assert len(moved) == 10 and all(0.05 <= b - a <= 0.06 for a, b in moved)
    c = faults.clock(s, 1.0, 2.0, ppm=1000.0)
    shifts = [b - a for (a, _), (b, _) in zip(s, c, strict=True)]
    assert max(shifts) == pytest.approx(0.001, abs=1e-4) and min(shifts) == 0.0
    assert [t for t, _ in c] == sorted(t for t, _ in c)


def test_a_receiver_at_the_senders_baud_reads_every_byte_and_at_another_reads_garbage() -> None:
    data = bytes(range(256))
    assert faults.uart_receive(data, 9600, 9600) == data
    wrong = faults.uart_receive(data, 19200, 9600)
    assert wrong != data and len(wrong) < len(data)  # twice as fast: bytes merge
    assert faults.uart_receive(b"\x00", 4800, 9600)[:1] == b"\x00"  # a slow zero reads as zero first


def test_baud_fault_breaks_the_frames_of_its_span(streams: dict) -> None:
    s = streams["kvh"]
    out = faults.baud(s, 1.0, 2.0, 9600, 4800)
    assert outside_same(s, out, 1.0, 2.0)
    good = decode("kvh", s, 4800)
    assert len(decode("kvh", out, 4800)) <= len(good) - 9


def test_gps_outage_keeps_the_epochs_and_reports_no_fix(streams: dict) -> None:
    fix = [(t, superstar2.encode(_with_fix(f))) for t, b in streams["superstar2"]
           for f in superstar2.Decoder().feed(b, t)]
    out = faults.gps_outage(fix, 1.0, 3.0)
    frames = decode("superstar2", out, 19200)
    assert [f.t for f in frames] == [t for t, _ in fix]  # every epoch still comes, on time
    inside = [f for f in frames if 1.0 <= f.t < 3.0]
    assert len(inside) == 2
    for f in inside:
        assert isinstance(f, GpsFrame) and f.mode in NO_FIX and f.sats == 0 and f.hfom == faults.NO_FIX_FOM
    assert all(f.mode == "3d" for f in frames if not 1.0 <= f.t < 3.0)


def test_gps_outage_of_nmea_sentences_gives_fix_quality_0() -> None:
    gga = GpsFrame("superstar2", "GGA", None, lat=0.55, lon=2.07, height=15.0, sats=8, hdop=1.1, mode="3d",
                   tod=3600.0, extra={"talker": "GP", "quality": 1})
    sentence = superstar2.encode(gga)
    (out,) = faults.gps_outage([(0.5, sentence)], 0.0, 1.0)
    assert b",0," in out[1] and out[1] != sentence
    (f,) = decode("superstar2", [out], 19200)
    assert f.mode == "none" and f.extra["quality"] == 0


def _with_fix(f: GpsFrame) -> GpsFrame:
    import dataclasses

    from drivers.superstar2.messages import OP_MODE_NAVIGATION

    return dataclasses.replace(f, mode="3d", sats=7, hfom=2.0, vfom=3.0, hdop=1.0, vdop=1.5,
                               extra={k: v for k, v in f.extra.items() if k != "nav_mode"}
                               | {"op_mode": OP_MODE_NAVIGATION})


def _can(n: int, step: float = 0.01) -> list:
    return [(k * step, can.Message(timestamp=k * step, arbitration_id=0x18F02A80, data=bytes(8)))
            for k in range(n)]


def test_can_faults() -> None:
    s = _can(300)
    dropped = faults.can_drop(s, 1.0, 2.0, 0.5, random.Random(3))
    assert 30 < len(s) - len(dropped) < 70 and outside_same(s, dropped, 1.0, 2.0)
    off = faults.bus_off(s, 1.0, 2.0)
    assert len(off) == 200
    err = faults.can_error(s, 1.0, 2.0, random.Random(3), rate=50)
    errors = [m for _, m in err if m.is_error_frame]
    assert 20 < len(errors) < 90
    flood = faults.babble(s, 1.0, 2.0, random.Random(3), load=0.5, bitrate=250_000, can_id=0x001)
    extra = [(t, m) for t, m in flood if m.arbitration_id == 0x001]
    bits = len(extra) * faults.BABBLE_BITS
    assert bits == pytest.approx(0.5 * 250_000, rel=0.02)
    assert all(1.0 <= t < 2.0 for t, _ in extra)
