"""Simulated firmware: the real command bytes in, the documented reply out, and changes that show up in
the stream (docs/devices.md#simulated-firmware)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import imu440, kvh, superstar2
from drivers.frames import HeadingFrame, ImuDeltaFrame, ImuFrame, MessageFrame
from drivers.imu440.crc import crc16
from drivers.kvh.sentences import PROPRIETARY
from firmware_sim.compass_model import compass_headings
from firmware_sim.devices import Imu440, Kvh, Superstar2
from firmware_sim.errors import IMU440, imu_output
from firmware_sim.gps_model import gps_fixes
from firmware_sim.segments import scenario_from_dict
from firmware_sim.trajectory import generate

SCENARIO = scenario_from_dict({
    "start": {"lat": 32.0, "lon": 118.8, "height": 20.0, "heading": 30.0},
    "segments": [{"kind": "standstill", "duration": 5}, {"kind": "accelerate", "speed": 10.0},
                 {"kind": "cruise", "duration": 60}]})
TRUTH = generate(SCENARIO, 100.0)
SAMPLES = imu_output(TRUTH, IMU440, seed=3)
FIXES = gps_fixes(TRUTH, seed=3)
READINGS = compass_headings(TRUTH, seed=3)
UTC0 = SCENARIO.start.utc


def frames(device, data):
    dec = {"imu440": imu440.Decoder, "superstar2": superstar2.Decoder,
           "kvh": lambda: kvh.Decoder(replies=True)}[device]()
    out = dec.feed(data)
    assert dec.stats.checksum_errors == 0 and dec.pending == 0
    return out


def streamed(dev, t0, t1):
    return frames(dev.name, b"".join(b for _, b in dev.output(t0, t1)))


# -- IMU-440 --------------------------------------------------------------------------------------------
PING_REPLY = bytes.fromhex("5555504B009EF4")


def test_imu_ping_bare_and_framed():
    dev = Imu440(SAMPLES)
    assert dev.handle(b"UUPK", 1.0) == PING_REPLY
    assert dev.handle(PING_REPLY, 1.1) == PING_REPLY
    # a framed ping split across two bursts is one ping, answered when it is whole
    assert dev.handle(PING_REPLY[:5], 1.2) == b"" and dev.handle(PING_REPLY[5:], 1.3) == PING_REPLY


def test_imu_get_packet_id_vr_t0_s1():
    dev = Imu440(SAMPLES)
    (ident,) = frames("imu440", dev.handle(bytes.fromhex("55554750024944233D"), 2.0))
    assert ident.kind == "ID" and ident.fields["model"].startswith("IMU440CA-200 ")
    (s1,) = frames("imu440", dev.handle(bytes.fromhex("55554750025331E1B7"), 2.005))
    k = 200  # the latest sample at 2.005 s
    assert s1.kind == "S1" and s1.accel == pytest.approx(tuple(SAMPLES.accel[k]), abs=1e-9)
    assert s1.gyro == pytest.approx(tuple(SAMPLES.gyro[k]), abs=1e-12)
    got = frames("imu440", dev.handle(imu440.packet("GP", b"VR") + imu440.packet("GP", b"T0"), 2.0))
    assert [f.kind for f in got] == ["VR", "T0"] and got[1].fields["data"] == bytes(28)


def test_imu_nak_for_what_it_cannot_do():
    dev = Imu440(SAMPLES)
    body = b"ZZ\x00"
    unknown = b"UU" + body + crc16(body).to_bytes(2, "big")
    replies = frames("imu440", dev.handle(imu440.packet("GP", b"A1") + imu440.packet("AR") + unknown, 1.0))
    assert replies == [MessageFrame("imu440", "NAK", None, {"type": t}) for t in ("GP", "AR", "ZZ")]


def test_imu_echo():
    dev = Imu440(SAMPLES)
    assert dev.handle(imu440.packet("CH", b"\x01UU\x02"), 0.5) == imu440.packet("CH", b"\x01UU\x02")


def test_imu_set_rate_and_type_take_effect():
    dev = Imu440(SAMPLES)
    before = streamed(dev, 0.0, 1.0)
    assert len(before) == 100 and all(f.kind == "S1" for f in before)
    # the worked example of docs/devices.md#worked-examples: divider 10, continuous type S1
    reply = dev.handle(bytes.fromhex("5555534609020001000A00035331CAAC"), 1.0)
    assert frames("imu440", reply) == [MessageFrame("imu440", "SF", None, {"ids": (1, 3)})]
    after = streamed(dev, 1.0, 2.0)
    assert len(after) == 10 and [f.seq for f in after] == list(range(100, 110))
    assert [round(f.t, 6) for f in _timed(dev, 2.0, 2.5)] == [2.0, 2.1, 2.2, 2.3, 2.4]
    dev.handle(imu440.encode(MessageFrame("imu440", "SF", None, {"settings": ((3, 0x5332),)})), 3.0)
    s2 = streamed(dev, 3.0, 4.0)
    assert len(s2) == 10 and all(isinstance(f, ImuDeltaFrame) for f in s2)
    # each S2 holds the increments of its period: the ten samples up to its own (310 at 3.1 s)
    assert s2[1].dvel == pytest.approx(tuple(SAMPLES.accel[301:311].sum(axis=0) * 0.01), abs=1e-6)
    assert s2[1].dtheta == pytest.approx(tuple(SAMPLES.gyro[301:311].sum(axis=0) * 0.01), abs=1e-8)


def _timed(dev, t0, t1):
    dec = imu440.Decoder()
    return [f for t, b in dev.output(t0, t1) for f in dec.feed(b, t)]


def test_imu_get_fields_and_refused_values():
    dev = Imu440(SAMPLES)
    get = imu440.encode(MessageFrame("imu440", "GF", None, {"ids": (1, 2, 3)}))
    assert frames("imu440", dev.handle(get, 0.0)) == [
        MessageFrame("imu440", "GF", None, {"settings": ((1, 1), (2, 5), (3, 0x5331))})]
    # one good field and one bad value: the unit sets the good one and NAKs the command
    sf = imu440.encode(MessageFrame("imu440", "SF", None, {"settings": ((1, 2), (3, 0x4131))}))
    assert frames("imu440", dev.handle(sf, 0.0)) == [MessageFrame("imu440", "SF", None, {"ids": (1,)}),
                                                     MessageFrame("imu440", "NAK", None, {"type": "SF"})]
    assert dev.divider == 2 and dev.packet_type == "S1"
    bad = imu440.encode(MessageFrame("imu440", "SF", None, {"settings": ((1, 3),)}))
    assert frames("imu440", dev.handle(bad, 0.0)) == [MessageFrame("imu440", "NAK", None, {"type": "SF"})]
    unknown_field = imu440.encode(MessageFrame("imu440", "GF", None, {"ids": (0x99,)}))
    assert frames("imu440", dev.handle(unknown_field, 0.0))[0].kind == "NAK"


def test_imu_eeprom_takes_effect_at_reset_and_quiet_mode_polls():
    dev = Imu440(SAMPLES)
    streamed(dev, 0.0, 0.5)
    wf = imu440.encode(MessageFrame("imu440", "WF", None, {"settings": ((1, 0),)}))
    assert frames("imu440", dev.handle(wf, 0.5)) == [MessageFrame("imu440", "WF", None, {"ids": (1,)})]
    assert len(streamed(dev, 0.5, 1.0)) == 50  # EEPROM only: RAM still says 100 Hz
    rf = imu440.encode(MessageFrame("imu440", "RF", None, {"ids": (1,)}))
    assert frames("imu440", dev.handle(rf, 1.0))[0].fields["settings"] == ((1, 0),)
    assert dev.handle(imu440.packet("SR"), 1.0) == imu440.packet("SR")
    assert streamed(dev, 1.0, 2.0) == []  # quiet after the restart
    (s1,) = frames("imu440", dev.handle(imu440.packet("GP", b"S1"), 2.0))
    assert s1.seq == 0  # the counter restarted


def test_imu_baud_change_and_a_line_too_slow():
    dev = Imu440(SAMPLES)
    sf = imu440.encode(MessageFrame("imu440", "SF", None, {"settings": ((2, 2),)}))
    dev.handle(sf, 0.0)
    assert dev.baud == 38400 and len(streamed(dev, 0.0, 1.0)) == 100  # 8.1 ms of every 10 ms
    dev.handle(imu440.encode(MessageFrame("imu440", "SF", None, {"settings": ((2, 0),)})), 1.0)
    dec = imu440.Decoder(9600)
    got = [f for t, b in dev.output(1.0, 2.0) for f in dec.feed(b, t)]
    # 32.3 ms per packet at 9600 baud: one in four goes out, the counter shows the rest lost
    assert 24 <= len(got) <= 26 and dev.dropped >= 74
    assert dec.stats.counters["packets_lost"] == sum(np.diff([f.seq for f in got]) - 1)


# -- Superstar II ---------------------------------------------------------------------------------------
def test_gps_default_stream_and_no_fix_before_first_fix():
    dev = Superstar2(FIXES, UTC0)
    got = streamed(dev, 0.0, 60.0)
    assert len(got) == 60 and [f.utc - UTC0 for f in got] == list(range(60))
    early, late = got[10], got[50]
    assert early.mode == "init" and early.sats == 0 and early.extra["op_mode"] == 0
    assert late.mode == "3d" and late.extra["op_mode"] == 3 and late.sats == FIXES.sats[50]
    assert (late.lat, late.lon) == (FIXES.lat[50], FIXES.lon[50])


def test_gps_request_rate_stop_version_and_refusal():
    dev = Superstar2(FIXES, UTC0)
    # every 5 s: request #20 with one data byte
    reply = frames("superstar2", dev.handle(superstar2.packet(0x94, b"\x05"), 0.5))
    assert reply == [MessageFrame("superstar2", "ss2-126", None, {"data": bytes([20, 0, 0, 0, 0])})]
    assert [f.utc - UTC0 for f in streamed(dev, 0.5, 21.0)] == [5, 10, 15, 20]
    # gpsd's bare request (the worked example in docs/devices.md#worked-examples): back to 1 Hz
    dev.handle(bytes.fromhex("01946B000001"), 21.0)
    assert len(streamed(dev, 21.0, 26.0)) == 5
    dev.handle(superstar2.packet(0x94, b"\xff"), 26.0)
    assert streamed(dev, 26.0, 40.0) == []
    ack, version = frames("superstar2", dev.handle(superstar2.packet(0xAD), 40.0))
    assert ack.fields["data"][:2] == bytes([45, 0]) and version.kind == "ss2-45"
    (refused,) = frames("superstar2", dev.handle(superstar2.packet(0xA1), 41.0))
    assert refused.fields["data"][:2] == bytes([33, 1])


# -- KVH C100 -------------------------------------------------------------------------------------------
def test_compass_rate_type_and_baud_commands():
    dev = Kvh(READINGS)
    ten = streamed(dev, 0.0, 1.0)
    assert len(ten) == 10 and all(isinstance(f, HeadingFrame) and f.kind == "HDM" for f in ten)
    assert ten[3].heading == pytest.approx(READINGS.heading[3], abs=math.radians(0.051))
    assert dev.handle(b"=r,60\r", 1.0) == b">"
    assert [f.t for f in _kvh_timed(dev, 1.0, 5.0)] == [1.0, 2.0, 3.0, 4.0]
    assert dev.handle(b"=t,1\r", 5.0) == b">"
    got = streamed(dev, 5.0, 7.0)
    assert [f.kind for f in got] == [PROPRIETARY] * 2
    assert got[0].heading == pytest.approx(READINGS.heading[50], abs=math.radians(0.051))
    assert dev.handle(b"=b,96\r", 7.0) == b">" and dev.baud == 9600
    assert dev.handle(b"=r,0\r=t,0\r", 7.0) == b">>"
    assert streamed(dev, 7.0, 9.0) == []


def _kvh_timed(dev, t0, t1):
    dec = kvh.Decoder()
    return [f for t, b in dev.output(t0, t1) for f in dec.feed(b, t)]


def test_compass_ignores_what_it_does_not_understand():
    dev = Kvh(READINGS)
    assert dev.handle(b"=x,1\r", 0.0) == b""
    assert dev.handle(b"=t,7\r", 0.0) == b"" and dev.output_type == "nmea"


def test_imu_s1_values_are_the_samples():
    dev = Imu440(SAMPLES)
    got = streamed(dev, 10.0, 11.0)
    assert all(isinstance(f, ImuFrame) for f in got)
    np.testing.assert_allclose([f.accel for f in got], SAMPLES.accel[1000:1100], atol=1e-9)
    np.testing.assert_allclose([f.temperature for f in got], SAMPLES.temperature[1000:1100], atol=1e-9)


def test_imu_s1_bytes_are_the_drivers_encoding():
    dev = Imu440(SAMPLES)
    s = SAMPLES
    for k, (_, data) in enumerate(dev.output(0.0, 3.0)):
        frame = ImuFrame("imu440", "S1", None, tuple(s.accel[k]), tuple(s.gyro[k]), float(s.temperature[k]),
                         tuple(s.rate_temperature[k]), None, 0, k)
        assert data == imu440.encode(frame)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([1, 2, 3, 5, 6, 7, 0x99]), st.integers(0, 0xFFFF)), min_size=1,
                max_size=4))
def test_imu_set_then_get_fields_property(pairs):
    dev = Imu440(SAMPLES)
    valid = {1: lambda v: v in (0, 1, 2, 4, 5, 10, 20, 25, 50), 2: lambda v: v <= 6,
             3: lambda v: v in (0x5331, 0x5332), 5: lambda v: True, 6: lambda v: True, 7: lambda v: v == 0}
    good = [(f, v) for f, v in pairs if f in valid and valid[f](v)]
    sf = imu440.encode(MessageFrame("imu440", "SF", None, {"settings": tuple(pairs)}))
    replies = frames("imu440", dev.handle(sf, 0.0))
    expect = ([MessageFrame("imu440", "SF", None, {"ids": tuple(f for f, _ in good)})] if good else [])
    expect += [MessageFrame("imu440", "NAK", None, {"type": "SF"})] if len(good) < len(pairs) else []
    assert replies == expect
    final = dict(good)
    if final:
        gf = imu440.encode(MessageFrame("imu440", "GF", None, {"ids": tuple(final)}))
        (got,) = frames("imu440", dev.handle(gf, 0.0))
        assert dict(got.fields["settings"]) == final


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 9999))
def test_compass_any_rate_property(per_minute):
    dev = Kvh(READINGS)
    assert dev.handle(f"=r,{per_minute}\r".encode(), 0.0) == b">"
    sent = dev.output(0.0, 30.0)
    expected = 0 if per_minute == 0 else math.ceil(30.0 * min(per_minute / 60.0, 10.0) - 1e-9)
    assert len(sent) == expected
    assert np.all(np.diff([t for t, _ in sent]) >= 0.1 - 1e-9)
