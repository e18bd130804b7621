"""Superstar II codec: the worked examples of docs/devices.md#worked-examples, every message and sentence both
ways, streaming, resync and corruption on mixed binary + NMEA streams."""

from __future__ import annotations

import calendar
import dataclasses
import math
import random
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import nmea
from drivers.frames import GpsFrame, MessageFrame
from drivers.superstar2 import Decoder, encode, packet, request
from drivers.superstar2 import messages as m
from drivers.superstar2.nmea_sentences import SENTENCES
from tests.streamcheck import check_corruption, check_split_invariant, decode_all

DEV = "superstar2"
# Message #20's data as docs/devices.md#superstar-ii-messages lays it out, written out here independently of
# messages.py.
NAV20 = struct.Struct("<BBdBBHddffffffffHHBBBH")


def nav20_data(hours: int = 12, minute: int = 34, sec: float = 56.25, day: int = 23, month: int = 3,
               year: int = 2024, lat_deg: float = 32.1, lon_deg: float = -96.7, alt: float = 150.5,
               speed: float = 12.5, track_deg: float = 30.0, vn: float = 10.8, ve: float = 6.25,
               vu: float = -0.5, hfom: float = 2.5, vfom: float = 4.0, hdop10: int = 9, vdop10: int = 15,
               nav: int = 2, svs: int = 8, op_mode: int = 3, reserved: int = 0) -> bytes:
    return NAV20.pack(hours, minute, sec, day, month, year, math.radians(lat_deg), math.radians(lon_deg), alt,
                      speed, math.radians(track_deg), vn, ve, vu, hfom, vfom, hdop10, vdop10, nav, svs,
                      op_mode, reserved)


# -- the worked examples of docs/devices.md#worked-examples and hand-built packets ---------------------------
def test_request_worked_examples() -> None:
    req20 = bytes.fromhex("01 94 6B 00 00 01")
    req23 = bytes.fromhex("01 97 68 01 00 01 01")
    assert packet(0x94) == req20 and packet(0x97, b"\x00") == req23
    assert encode(request(20)) == req20 and encode(request(23, b"\x00")) == req23
    assert decode_all(Decoder, req20 + req23)[0] == [
        MessageFrame(DEV, "request", None, {"id": 20, "data": b""}),
        MessageFrame(DEV, "request", None, {"id": 23, "data": b"\x00"})]


def test_nav20_fields_land_where_the_message_table_puts_them() -> None:
    wire = packet(20, nav20_data(hours=12 | 0x20))
    assert len(wire) == 77 and wire[3] == 71
    [f] = Decoder().feed(wire)
    assert isinstance(f, GpsFrame) and f.kind == "ss2-20"
    assert f.utc == calendar.timegm((2024, 3, 23, 12, 34, 0)) + 56.25
    assert f.lat == pytest.approx(math.radians(32.1), abs=1e-15)
    assert f.lon == pytest.approx(math.radians(-96.7), abs=1e-15)
    assert (f.height, f.speed, f.hfom, f.vfom) == (150.5, 12.5, 2.5, 4.0)
    assert f.vel_enu == (6.25, pytest.approx(10.8, abs=1e-6), -0.5)  # east, north, up
    assert f.hdop == pytest.approx(0.9) and f.vdop == pytest.approx(1.5)
    assert (f.sats, f.mode) == (8, "3d")
    assert f.extra["utc_uncorrected"] is True and f.extra["op_mode"] == 3 and f.extra["nav_mode"] == 2
    assert encode(f) == wire


@pytest.mark.parametrize(("code", "mode"), [(0, "none"), (1, "init"), (2, "3d"), (3, "2d"), (4, "dgps-3d"),
                                            (5, "dgps-2d"), (6, "dead-reckoning"), (7, "none"), (8, "base"),
                                            (0x22, "3d")])
def test_nav_mode_codes(code: int, mode: str) -> None:
    wire = packet(20, nav20_data(nav=code))
    [f] = Decoder().feed(wire)
    assert f.mode == mode and f.extra["nav_mode"] == code & 0x1F and f.extra["confidence"] == code >> 5
    assert encode(f) == wire


@pytest.mark.parametrize("when", [(0, 0, 0, 0, 0), (2024, 2, 30, 12, 0), (65535, 12, 31, 23, 59),
                                  (2024, 3, 23, 24, 0), (2024, 3, 23, 12, 60)])
def test_invalid_date_keeps_its_fields(when: tuple[int, int, int, int, int]) -> None:
    year, month, day, hour, minute = when
    wire = packet(20, nav20_data(hours=hour, minute=minute, sec=0.0, day=day, month=month, year=year, nav=0))
    [f] = Decoder().feed(wire)
    assert f.utc is None and f.extra["utc_invalid"] == when
    assert encode(f) == wire


def test_leap_second_round_trips() -> None:
    wire = packet(20, nav20_data(hours=23, minute=59, sec=60.5, day=31, month=12, year=2016))
    [f] = Decoder().feed(wire)
    assert f.utc == calendar.timegm((2017, 1, 1, 0, 0, 0)) + 0.5
    assert encode(f) == wire


def test_encoder_derives_wire_fields_for_a_hand_made_frame() -> None:
    f = GpsFrame(DEV, "ss2-20", None, lat=0.5, lon=-1.5, height=10.0, vel_enu=(1.0, 2.0, 0.0), speed=2.25,
                 track=0.4, hfom=3.0, vfom=5.0, hdop=1.2, vdop=2.0, sats=9, mode="dgps-2d",
                 utc=calendar.timegm((2025, 7, 1, 8, 30, 0)) + 12.5)
    data = encode(f)[4:-2]
    hours, minute, sec, day, month, year, *_, hdop10, vdop10, nav, svs, op_mode, reserved = NAV20.unpack(data)
    assert (hours, minute, sec, day, month, year) == (8, 30, 12.5, 1, 7, 2025)
    assert (hdop10, vdop10, nav, svs, op_mode, reserved) == (12, 20, 5, 9, 0, 0)
    [back] = Decoder().feed(encode(f))
    assert (back.utc, back.mode, back.sats) == (f.utc, f.mode, f.sats)
    with pytest.raises(ValueError, match="needs lat"):
        encode(GpsFrame(DEV, "ss2-20", None))


def test_other_messages_by_hand() -> None:
    ack = packet(126, bytes([20, 1, 2, 3, 4]))
    ecef = packet(21, struct.pack("<dH", 345600.5, 2300) + bytes(range(69)))
    one = struct.pack("<BBIIB", 0x24, 180, 1000, 4097 << 2 | 1, 9)  # SBAS, PRN 5, slip flag set
    meas = packet(23, struct.pack("<bBBd", -3, 0, 1, 1234.5) + one)
    frames = decode_all(Decoder, ack + ecef + meas)[0]
    assert frames[0] == MessageFrame(DEV, "ss2-126", None, {"data": bytes([20, 1, 2, 3, 4])})
    assert frames[1].fields["tow"] == 345600.5 and frames[1].fields["week"] == 2300
    assert frames[1].fields["data"] == bytes(range(69))
    f23 = frames[2].fields
    assert f23["time_slew"] == pytest.approx(-3 * 1.75e-7) and f23["tow"] == 1234.5 and f23["count"] == 1
    [ms] = f23["measurements"]
    assert (ms["prn"], ms["sbas"], ms["cn0"], ms["slip"], ms["lock"]) == (5, True, 45.0, 1, 9)
    assert ms["code_phase"] == pytest.approx(1000 / 2095104000) and ms["carrier_phase"] == 4097 / 1024
    assert b"".join(map(encode, frames)) == ack + ecef + meas


def test_channel_status_and_version() -> None:
    chans = bytearray(b"\x00")
    chans += bytes([0x60 | 7, 45, 0x2C, 0x01, 44])  # PRN 7 used, el 45, az 256 + 44 = 300
    chans += bytes([0x00, 30, 200, (133 - 87) << 1, 38])  # SBAS PRN 133
    chans += bytes(5 * 10)
    ver = (b"MAIN 1.23".ljust(14, b"\0") + b"HW-PART".ljust(18, b"\0") + b"BOOT 2".ljust(37, b"\0")
           + b"SN123456".ljust(25, b"\0") + b"\x03")
    wire = packet(33, bytes(chans)) + packet(45, ver)
    f33, f45 = decode_all(Decoder, wire)[0]
    c = f33.fields["channels"]
    assert len(c) == 12 and c[0]["prn"] == 7 and c[0]["status"] == 3 and c[1]["prn"] == 133
    assert c[0]["elevation"] == pytest.approx(math.radians(45)) and c[0]["azimuth"] == pytest.approx(
        math.radians(300))
    assert f45.fields == {"main_sw": "MAIN 1.23", "hw_part": "HW-PART", "boot_sw": "BOOT 2",
                          "serial": "SN123456", "device_type": 3}
    assert encode(f33) + encode(f45) == wire


# -- the decoder's rules ------------------------------------------------------------------------------
def test_unknown_id_with_good_checksum_is_counted_and_skipped() -> None:
    fix = packet(20, nav20_data())
    frames, dec = decode_all(Decoder, packet(22, bytes(73)) + fix + packet(67, bytes(48)))
    assert len(frames) == 1 and dec.stats.unknown_messages == 2 and dec.stats.bytes_discarded == 0


def test_wrong_length_and_bad_checksum_are_rejected() -> None:
    fix = packet(20, nav20_data())
    short = packet(20, nav20_data()[:70])
    bad_sum = bytearray(fix)
    bad_sum[-1] ^= 1
    bad_23 = packet(23, struct.pack("<bBBd", 0, 0, 2, 0.0) + bytes(11))  # says 2 measurements, has 1
    big_request = packet(0x94, b"\x00\x00")
    frames, dec = decode_all(Decoder, short + bytes(bad_sum) + bad_23 + big_request + fix)
    assert frames == decode_all(Decoder, fix)[0]
    assert dec.stats.checksum_errors >= 1 and dec.stats.counters["bad_length"] >= 3


def test_nmea_bad_checksum_dropped_unknown_sentence_counted() -> None:
    gga = b"$GPGGA,123519.00,4807.03800,N,01131.00000,E,1,08,0.9,545.40,M,46.90,M,,*"
    good = nmea.sentence(gga[1:-1].decode())
    bad = good[:-4] + b"00\r\n"
    gsv = nmea.sentence("GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00")
    frames, dec = decode_all(Decoder, bad + gsv + good)
    assert [f.kind for f in frames] == ["GGA"] and dec.stats.unknown_messages == 1
    assert dec.stats.bytes_discarded == len(bad)


def test_nmea_worked_sentences() -> None:
    frames = decode_all(Decoder, b"".join([
        b"$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\r\n",
        b"$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\r\n",
        b"$GPVTG,054.7,T,034.4,M,005.5,N,010.2,K*48\r\n",
        b"$GNGSA,A,3,04,05,,09,12,,,24,,,,,2.5,1.3,2.1*27\r\n"]))[0]
    gga, rmc, vtg, gsa = frames
    assert gga.tod == 12 * 3600 + 35 * 60 + 19 and gga.lat == pytest.approx(math.radians(48 + 7.038 / 60))
    assert gga.lon == pytest.approx(math.radians(11 + 31 / 60)) and gga.height == 545.4 and gga.sats == 8
    assert gga.mode == "3d" and gga.extra["geoid_sep"] == 46.9 and gga.extra["quality"] == 1
    assert rmc.utc == calendar.timegm((1994, 3, 23, 12, 35, 19))
    assert rmc.speed == pytest.approx(22.4 * 1852 / 3600)
    assert rmc.track == pytest.approx(math.radians(84.4)) and rmc.extra["magvar"] == pytest.approx(
        math.radians(-3.1))
    assert vtg.speed == pytest.approx(10.2 / 3.6) and vtg.track == pytest.approx(math.radians(54.7))
    assert vtg.mode == "none" and vtg.extra["faa_mode"] is None
    assert gsa.extra["talker"] == "GN" and gsa.extra["prns"][:4] == (4, 5, None, 9) and gsa.sats == 5
    assert (gsa.pdop, gsa.hdop, gsa.vdop, gsa.mode) == (2.5, 1.3, 2.1, "3d")
    assert decode_all(Decoder, b"".join(map(encode, frames)))[0] == frames


def test_nmea_encoder_derives_codes_from_the_mode() -> None:
    gga = GpsFrame(DEV, "GGA", None, lat=0.1, lon=0.2, height=5.0, mode="dgps-3d", tod=3600.0)
    assert encode(gga).split(b",")[6] == b"2"
    [back] = Decoder().feed(encode(gga))
    assert back.mode == "dgps-3d" and back.extra["talker"] == "GP"
    moved = dataclasses.replace(back, mode="dead-reckoning")  # kept quality 2 no longer fits: derive 6
    assert encode(moved).split(b",")[6] == b"6"
    rmc = GpsFrame(DEV, "RMC", None, mode="none", utc=1.7e9)
    assert encode(rmc).split(b",")[2] == b"V" and Decoder().feed(encode(rmc))[0].mode == "none"


# -- hypothesis: every frame type ---------------------------------------------------------------------
f32 = st.floats(width=32, allow_nan=False)
f64 = st.floats(allow_nan=False)
u1, u2 = st.integers(0, 0xFF), st.integers(0, 0xFFFF)


@st.composite
def nav20_frames(draw: st.DrawFn) -> GpsFrame:
    code = draw(st.integers(0, 31))
    extra = {"utc_uncorrected": draw(st.booleans()), "hours_reserved": draw(st.integers(0, 3)),
             "utc_seconds": draw(st.floats(0.0, 61.0, exclude_max=True)), "nav_mode": code,
             "confidence": draw(st.integers(0, 7)), "sv_flags": draw(st.integers(0, 15)), "op_mode": draw(u1),
             "reserved": draw(u2)}
    if draw(st.booleans()):
        minute = draw(st.integers(calendar.timegm((1980, 1, 6, 0, 0, 0)) // 60, 4102444799 // 60))
        utc = float(minute * 60) + extra["utc_seconds"]
    else:
        utc = None
        extra["utc_invalid"] = (draw(st.integers(0, 1969)), draw(u1), draw(u1), draw(st.integers(0, 31)),
                                draw(u1))
    return GpsFrame(DEV, "ss2-20", None, lat=draw(f64), lon=draw(f64), height=draw(f32),
                    vel_enu=(draw(f32), draw(f32), draw(f32)), speed=draw(f32), track=draw(f32),
                    hfom=draw(f32), vfom=draw(f32), hdop=draw(u2) * 0.1, vdop=draw(u2) * 0.1,
                    sats=draw(st.integers(0, 15)), mode=m.MODE_OF_CODE.get(code, "none"), utc=utc,
                    extra=extra)


@st.composite
def measurement(draw: st.DrawFn) -> dict:
    return {"prn": draw(st.integers(1, 32)), "sbas": draw(st.booleans()), "flags": draw(st.integers(0, 3)),
            "cn0": draw(u1) * m.CN0_23, "code_phase": draw(st.integers(0, 2**32 - 1)) * m.CODE_PHASE,
            "carrier_phase": draw(st.integers(0, 2**30 - 1)) * m.CARRIER_PHASE,
            "slip": draw(st.integers(0, 1)), "carrier_bit1": draw(st.integers(0, 1)), "lock": draw(u1)}


@st.composite
def channel(draw: st.DrawFn) -> dict:
    aux = draw(st.integers(0, 127))
    prn = draw(st.integers(1, 31)) if draw(st.booleans()) else aux + m.SBAS_PRN_BASE
    return {"prn": prn, "status": draw(st.integers(0, 7)), "elevation": draw(st.integers(-128, 127)) * m.DEG,
            "azimuth": draw(st.integers(0, 511)) * m.DEG, "aux": aux, "cn0": draw(u1)}


def _text(n: int) -> st.SearchStrategy[str]:
    latin1 = st.characters(min_codepoint=0, max_codepoint=255)
    return st.text(latin1, max_size=n).map(lambda s: s.rstrip("\0"))


def _msg(kind: str, **fields: st.SearchStrategy) -> st.SearchStrategy[MessageFrame]:
    return st.fixed_dictionaries(fields).map(lambda f: MessageFrame(DEV, kind, None, f))


binary_frames = st.one_of(
    nav20_frames(),
    _msg("ss2-21", tow=f64, week=u2, data=st.binary(min_size=69, max_size=69)),
    st.lists(measurement(), max_size=22).flatmap(lambda ms: _msg(
        "ss2-23", time_slew=st.integers(-128, 127).map(lambda k: k * m.SLEW), reserved=u1,
        count=st.just(len(ms)), tow=f64, measurements=st.just(tuple(ms)))),
    _msg("ss2-33", reserved=u1, channels=st.lists(channel(), min_size=12, max_size=12).map(tuple)),
    _msg("ss2-45", main_sw=_text(14), hw_part=_text(18), boot_sw=_text(37), serial=_text(25), device_type=u1),
    _msg("ss2-126", data=st.binary(min_size=5, max_size=5)),
    _msg("request", id=st.integers(0, 127), data=st.binary(max_size=1)),
)


@settings(max_examples=300, deadline=None)
@given(binary_frames)
def test_binary_frame_round_trip(frame: GpsFrame | MessageFrame) -> None:
    wire = encode(frame)
    frames, dec = decode_all(Decoder, wire)
    assert frames == [frame] and dec.stats.bytes_discarded == 0
    assert encode(frames[0]) == wire


@settings(max_examples=300, deadline=None)
@given(hours=st.integers(0, 24) | u1, minute=st.integers(0, 60) | u1, sec=st.floats(),
       day=st.integers(0, 32) | u1, month=st.integers(0, 13) | u1, year=st.integers(1969, 2200) | u2,
       lat=st.floats(), lon=st.floats(), f4=st.lists(f32, min_size=8, max_size=8),
       hdop=u2, vdop=u2, nav=u1, svs=u1, op_mode=u1, reserved=u2)
def test_any_nav20_bytes_come_back_identical(hours: int, minute: int, sec: float, day: int, month: int,
                                             year: int, lat: float, lon: float, f4: list[float], hdop: int,
                                             vdop: int, nav: int, svs: int, op_mode: int,
                                             reserved: int) -> None:
    wire = packet(20, NAV20.pack(hours, minute, sec, day, month, year, lat, lon, *f4, hdop, vdop, nav, svs,
                                 op_mode, reserved))
    [f] = Decoder().feed(wire)
    assert encode(f) == wire


@settings(max_examples=200, deadline=None)
@given(kind=st.sampled_from([21, 23, 33, 45, 126, 0x94, 0xAD]), data=st.data())
def test_any_other_bytes_come_back_identical(kind: int, data: st.DataObject) -> None:
    if kind == 23:
        n = data.draw(st.integers(0, 22))
        body = data.draw(st.binary(min_size=2, max_size=2)) + bytes([n]) + data.draw(
            st.binary(min_size=8 + 11 * n, max_size=8 + 11 * n))
    else:
        size = m.DATA_LENGTH.get(kind)
        body = data.draw(st.binary(min_size=size, max_size=size) if size else st.binary(max_size=1))
    wire = packet(kind, body)
    [f] = Decoder().feed(wire)
    assert encode(f) == wire


_PIECES = st.sampled_from([b"\x01", b"$", b"*", b",", b"\r\n", b"\x14\xeb", b"GPGGA"]) | st.binary(max_size=8)


@settings(max_examples=200, deadline=None)
@given(st.lists(_PIECES, max_size=60))
def test_arbitrary_bytes_never_raise_and_split_alike(pieces: list[bytes]) -> None:
    data = b"".join(pieces)
    whole, _ = decode_all(Decoder, data)
    split, dec = decode_all(Decoder, data, range(1, len(data), 7))
    assert split == whole and dec.stats.bytes_in == len(data)


# NMEA: frames at the printed resolution come back to within half its step.
_lat = st.floats(-math.pi / 2, math.pi / 2)
_lon = st.floats(-math.pi, math.pi)
_opt = st.none() | st.floats(0.0, 9999.0)
_talker = st.sampled_from(["GP", "GN", "GL"])
_MIN_STEP = math.radians(1e-5 / 60)


@st.composite
def nmea_frames(draw: st.DrawFn) -> GpsFrame:
    kind = draw(st.sampled_from(SENTENCES))
    talker = draw(_talker)
    if kind == "GGA":
        q = draw(st.integers(0, 8))
        height = draw(st.none() | st.floats(-500.0, 9000.0))
        return GpsFrame(DEV, kind, None, lat=draw(_lat), lon=draw(_lon), height=height, hdop=draw(_opt),
                        sats=draw(st.integers(0, 24)), mode=_nmea_mode("GGA", q, height),
                        tod=draw(st.floats(0.0, 86399.99)),
                        extra={"talker": talker, "quality": q,
                               "geoid_sep": draw(st.none() | st.floats(-100, 100)), "dgps_age": draw(_opt),
                               "dgps_station": draw(st.none() | st.just("0042"))})
    if kind == "RMC":
        status, faa = draw(st.sampled_from(["A", "V"])), draw(st.sampled_from([None, "A", "D", "E", "N"]))
        return GpsFrame(DEV, kind, None, lat=draw(_lat), lon=draw(_lon), speed=draw(st.floats(0.0, 500.0)),
                        track=draw(st.floats(0.0, 2 * math.pi)), mode=_nmea_mode("RMC", status, faa),
                        utc=draw(st.floats(315964800.0, 3471292799.0)),
                        extra={"talker": talker, "status": status, "faa_mode": faa,
                               "magvar": draw(st.none() | st.floats(-0.5, 0.5))})
    if kind == "VTG":
        faa = draw(st.sampled_from([None, "A", "D", "E", "N"]))
        return GpsFrame(DEV, kind, None, speed=draw(st.none() | st.floats(0.0, 500.0)),
                        track=draw(st.none() | st.floats(0.0, 2 * math.pi)), mode=_nmea_mode("VTG", faa),
                        extra={"talker": talker, "track_mag": draw(st.none() | st.floats(0.0, 2 * math.pi)),
                               "faa_mode": faa})
    fix = draw(st.sampled_from([None, 1, 2, 3]))
    prns = tuple(draw(st.lists(st.none() | st.integers(1, 99), min_size=12, max_size=12)))
    return GpsFrame(DEV, kind, None, pdop=draw(_opt), hdop=draw(_opt), vdop=draw(_opt),
                    sats=sum(p is not None for p in prns), mode=_nmea_mode("GSA", fix),
                    extra={"talker": talker, "selection": draw(st.sampled_from("AM")), "fix": fix,
                           "prns": prns})


def _nmea_mode(kind: str, *codes: object) -> str:
    """The mode each sentence's codes mean (module docstring of nmea_sentences; gpsd's readings)."""
    if kind == "GGA":
        q, height = codes
        fix = {1: "{}", 3: "{}", 2: "dgps-{}", 4: "dgps-{}", 5: "dgps-{}"}.get(q)
        if q == 6:
            return "dead-reckoning"
        return "none" if fix is None else fix.format("3d" if height is not None else "2d")
    faa_mode = {"A": "2d", "D": "dgps-2d", "E": "dead-reckoning", "N": "none", None: "none"}
    if kind == "RMC":
        status, faa = codes
        return "none" if status != "A" else faa_mode["A" if faa is None else faa]
    if kind == "VTG":
        return faa_mode[codes[0]]
    return {2: "2d", 3: "3d"}.get(codes[0], "none")


def _close(a: object, b: object, tol: float) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= tol
    return a == b


@settings(max_examples=300, deadline=None)
@given(nmea_frames())
def test_nmea_frame_round_trip(frame: GpsFrame) -> None:
    wire = encode(frame)
    assert len(wire) <= nmea.MAX_LENGTH
    [back] = decode_all(Decoder, wire)[0]
    tol = {"lat": _MIN_STEP, "lon": _MIN_STEP, "height": 0.005, "hdop": 0.05, "pdop": 0.05, "vdop": 0.05,
           "speed": 0.0005 * 1852 / 3600, "track": math.radians(0.005), "tod": 0.005, "utc": 0.005}
    for name in (*tol, "sats", "mode"):
        assert _close(getattr(back, name), getattr(frame, name), tol.get(name, 0) + 1e-9), name
    ex_tol = {"geoid_sep": 0.005, "dgps_age": 0.05, "magvar": math.radians(0.005),
              "track_mag": math.radians(0.005)}
    assert back.extra.keys() == frame.extra.keys()
    for k, v in frame.extra.items():
        assert _close(back.extra[k], v, ex_tol.get(k, 0) + 1e-9), k
    if frame.kind != "VTG":  # VTG prints one speed twice (knots, km/h): the second is rounded anew
        assert encode(back) == wire  # the printed form is a fixed point


# -- streams ------------------------------------------------------------------------------------------
def _mixed_stream(rng: random.Random, seconds: int) -> list[bytes]:
    """What the port carries: per second a #20 fix, GGA and RMC; now and then a #33, a #23, a GSA."""
    t0 = calendar.timegm((2024, 3, 23, 12, 0, 0))
    out = []
    for k in range(seconds):
        utc = t0 + k
        lat, lon = math.radians(32.0 + 1e-5 * k), math.radians(-96.0 - 2e-5 * k)
        out.append(packet(20, nav20_data(hours=12, minute=k // 60, sec=float(k % 60),
                                         lat_deg=math.degrees(lat), lon_deg=math.degrees(lon),
                                         speed=rng.uniform(0, 30))))
        out.append(encode(GpsFrame(DEV, "GGA", None, lat=lat, lon=lon, height=150.0, hdop=0.9, sats=8,
                                   mode="3d", tod=utc % 86400.0, extra={"talker": "GP", "quality": 1})))
        out.append(encode(GpsFrame(DEV, "RMC", None, lat=lat, lon=lon, speed=12.0, track=0.5, mode="2d",
                                   utc=float(utc))))
        if k % 3 == 0:
            out.append(packet(33, bytes(rng.getrandbits(8) for _ in range(61))))
            two = bytes(rng.getrandbits(8) for _ in range(22))
            out.append(packet(23, struct.pack("<bBBd", 0, 0, 2, 1.0 * k) + two))
            gsa = {"talker": "GP", "selection": "A", "fix": 3, "prns": (4, 5, 9)}
            out.append(encode(GpsFrame(DEV, "GSA", None, pdop=1.8, hdop=0.9, vdop=1.5, sats=3, mode="3d",
                                       extra=gsa)))
    return out


def test_split_invariant_on_mixed_stream() -> None:
    rng = random.Random(7)
    data = b"".join(_mixed_stream(rng, 12))
    check_split_invariant(Decoder, data, rng)


@pytest.mark.parametrize("seed", range(8))
def test_corruption_on_mixed_stream(seed: int) -> None:
    check_corruption(Decoder, _mixed_stream(random.Random(seed), 30), seed)


def test_timestamps_follow_the_baud_rate() -> None:
    fix = packet(20, nav20_data())
    gga = encode(GpsFrame(DEV, "GGA", None, tod=1.0, mode="none", extra={"talker": "GP", "quality": 0}))
    frames = Decoder(baud=19200).feed(b"\r\n" + fix + gga, t_rx=100.0)
    assert [f.t for f in frames] == [pytest.approx(100.0 + 2 * 10 / 19200),
                                     pytest.approx(100.0 + (2 + 77) * 10 / 19200)]
