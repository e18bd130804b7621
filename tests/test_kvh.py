"""KVH C100: heading sentences, commands, the ``>`` reply; exact bytes back, streaming and resync."""

from __future__ import annotations

import math
import random
from collections import Counter
from functools import reduce
from operator import xor

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers import registry
from drivers.frames import HeadingFrame, MessageFrame, frame_to_dict
from drivers.kvh import Decoder, encode
from tests.streamcheck import check_corruption, check_split_invariant, corrupt, decode_all


def nmea_bytes(body: str, check: str = "%02X", end: bytes = b"\r\n") -> bytes:
    """A sentence built here by the NMEA definition (XOR of the body), independent of drivers.nmea."""
    ck = check % reduce(xor, body.encode(), 0) if check else ""
    return f"${body}{'*' if check else ''}{ck}".encode() + end


def decode(data: bytes, **kw) -> tuple[list, Decoder]:
    dec = Decoder(**kw)
    frames = dec.feed(data) + dec.finish()
    return frames, dec


# -- the worked examples (docs/devices.md#worked-examples) ---------------------------------------------------
def test_worked_examples():
    (hdm,), _ = decode(b"$HCHDM,123.4,M*2D\r\n")
    (hdt,), _ = decode(b"$HCHDT,123.4,T*2D\r\n")
    assert hdm == HeadingFrame("kvh", "HDM", None, math.radians(123.4), true=False)
    assert hdt == HeadingFrame("kvh", "HDT", None, math.radians(123.4), true=True)
    assert encode(hdm) == b"$HCHDM,123.4,M*2D\r\n"
    assert encode(HeadingFrame("kvh", "HDT", None, math.radians(123.4), True)) == b"$HCHDT,123.4,T*2D\r\n"


def test_usual_spelling_is_zero_padded_tenths():
    assert encode(HeadingFrame("kvh", "HDM", None, math.radians(5.0))) == nmea_bytes("HCHDM,005.0,M")
    assert encode(HeadingFrame("kvh", "HDM", None, math.radians(-90.0))) == nmea_bytes("HCHDM,270.0,M")
    assert encode(HeadingFrame("kvh", "HDM", None, math.radians(359.97))) == nmea_bytes("HCHDM,360.0,M")


# -- every spelling a compass may use comes back byte for byte -----------------------------------------
SPELLINGS = [
    ("HCHDM,5.0,M", 5.0), ("HCHDM,05.0,M", 5.0), ("HCHDM,5,M", 5.0), ("HCHDM,45,M", 45.0),
    ("HCHDM,123,M", 123.0), ("HCHDM,123.4,M,", 123.4), ("HCHDT,0.0,T,", 0.0), ("HEHDT,359.9,T", 359.9),
    ("HCHDG,101.1,", 101.1), ("HCHDG,101.1", 101.1), ("HCHDG,101.1,,,7.1,W", 101.1),
    ("HCHDG,090.0,2.5,E,13.0,W", 90.0), ("HCHDG,90.0,0.0,W,,", 90.0), ("HCHDG,7,02.5,E,3,E,", 7.0),
    ("HCHDM,360.0,M", 360.0),
]


@pytest.mark.parametrize(("body", "deg"), SPELLINGS)
def test_spellings_round_trip(body, deg):
    raw = nmea_bytes(body)
    (frame,), dec = decode(raw)
    assert frame.heading == pytest.approx(math.radians(deg), abs=1e-12)
    assert frame.kind == body[2:5]
    assert frame.true == (body[2:5] == "HDT")
    assert encode(frame) == raw
    assert dec.stats.bytes_discarded == 0
    assert decode(encode(frame))[0] == [frame]
    assert frame_to_dict(frame)["extra"] == {k: list(v) if isinstance(v, tuple) else v
                                             for k, v in frame.extra.items()}


def test_lower_case_checksum_accepted_and_sent_upper_case():
    (f,), _ = decode(b"$HCHDG,101.1,,,7.1,W*3c\r\n")
    assert f.variation == pytest.approx(math.radians(-7.1)) and f.extra == {}
    assert encode(f) == b"$HCHDG,101.1,,,7.1,W*3C\r\n"


def test_hdg_deviation_and_variation_east_positive():
    (f,), _ = decode(nmea_bytes("HCHDG,090.0,2.5,E,13.0,W"))
    assert f.deviation == pytest.approx(math.radians(2.5))
    assert f.variation == pytest.approx(math.radians(-13.0))
    assert not f.true
    (g,), _ = decode(nmea_bytes("HCHDG,101.1,,,,"))
    assert g.deviation is None and g.variation is None and g.extra == {}


def test_checksum_required_unless_told():
    raw = b"$HCHDM,123.4,M\r\n"
    frames, dec = decode(raw)
    assert frames == [] and dec.stats.bytes_discarded == len(raw)
    (f,), dec = decode(raw, require_checksum=False)
    assert f.heading == pytest.approx(math.radians(123.4))
    assert encode(f) == raw
    (g,), _ = decode(b"$HCHDM,123.4,M*2D\r\n", require_checksum=False)  # a checksum is still checked
    assert g.extra == {}
    assert decode(b"$HCHDM,123.4,M*2E\r\n", require_checksum=False)[0] == []


def test_bad_checksum_counted_and_next_sentence_found():
    frames, dec = decode(b"$HCHDM,123.4,M*2E\r\n$HCHDT,123.4,T*2D\r\n")
    assert [f.kind for f in frames] == ["HDT"]
    assert dec.stats.checksum_errors == 1


@pytest.mark.parametrize("body", ["HCHDM,1234.5,M", "HCHDM,12.34,M", "HCHDM,123.4,T", "HCHDM,abc,M",
                                  "HCHDM,,M", "HCHDM,123.4", "HCHDM,400.0,M", "HCHDM,123.4,M,X",
                                  "HCHDG,1.0,2.0,,,", "HCHDG,1.0,,E,,", "HCHDG,1.0,2.0,N,,", "HCHDM,-1.0,M"])
def test_fields_that_do_not_parse_skip_the_sentence(body):
    frames, dec = decode(nmea_bytes(body) + b"$HCHDM,123.4,M*2D\r\n")
    assert [f.kind for f in frames] == ["HDM"]
    assert dec.stats.counters == {"bad_fields": 1}
    assert dec.stats.bytes_discarded == 0


def test_other_sentences_are_unknown():
    frames, dec = decode(nmea_bytes("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,")
                         + nmea_bytes("HCXDR,A,1.0,D,PTCH"))
    assert frames == [] and dec.stats.unknown_messages == 2 and dec.stats.bytes_discarded == 0


def test_not_held_back_for_the_line_end():
    dec = Decoder()
    (f,) = dec.feed(b"$HCHDM,123.4,M*2D")
    assert f.kind == "HDM" and dec.pending == 0
    assert dec.feed(b"\r\n") == [] and dec.stats.bytes_discarded == 0
    (p,) = dec.feed(b"%123.4")
    assert p.kind == "%" and dec.pending == 0


def test_time_of_the_dollar_at_line_rate():
    dec = Decoder(baud=4800, replies=True)
    frames = dec.feed(b"\r\n$HCHDM,123.4,M*2D\r\n>", t_rx=10.0)
    assert frames[0].t == pytest.approx(10.0 + 2 * 10 / 4800)
    assert frames[1].t == pytest.approx(10.0 + 21 * 10 / 4800)


# -- commands, the reply, the proprietary sentence ----------------------------------------------------
COMMANDS = [(b"=b,48\r", "=b", {"baud": 4800}), (b"=b,96\r", "=b", {"baud": 9600}),
            (b"=t,0\r", "=t", {"output": "nmea"}), (b"=t,1\r", "=t", {"output": "kvh"}),
            (b"=t,2\r", "=t", {"output": "xy-corrected"}), (b"=t,3\r", "=t", {"output": "xy-uncorrected"}),
            (b"=r,6\r", "=r", {"messages_per_minute": 6}), (b"=r,60\r", "=r", {"messages_per_minute": 60}),
            (b"=r,600\r", "=r", {"messages_per_minute": 600}), (b">", ">", {})]


@pytest.mark.parametrize(("raw", "kind", "fields"), COMMANDS)
def test_commands_and_reply(raw, kind, fields):
    (f,), dec = decode(raw, replies=True)
    assert f == MessageFrame("kvh", kind, None, fields)
    assert encode(f) == raw
    assert dec.stats.bytes_discarded == 0


def test_reply_only_when_asked_for():
    data = b">$HCHDM,123.4,M*2D\r\n>"
    frames, dec = decode(data, replies=False)
    assert [f.kind for f in frames] == ["HDM"] and dec.stats.bytes_discarded == 2
    frames, dec = decode(data, replies=True)
    assert [f.kind for f in frames] == [">", "HDM", ">"] and dec.stats.bytes_discarded == 0


def test_reply_after_noise_needs_a_boundary():
    """After line noise a ``>`` counts only next to a line end or the start of the next packet."""
    frames, _ = decode(b"\x07>\x01\x02" + b"\x07\r\n>\x01" + b"\x07>$HCHDM,123.4,M*2D\r\n", replies=True)
    assert [f.kind for f in frames] == [">", ">", "HDM"]
    dec = Decoder(replies=True)
    assert dec.feed(b"\x07>") == [] and dec.pending == 1  # the next byte tells
    assert [f.kind for f in dec.feed(b">")] == [">", ">"]


def test_command_waits_for_its_cr_and_takes_lf():
    dec = Decoder()
    assert dec.feed(b"=r,60") == [] and dec.pending == 5
    assert dec.feed(b"0\n") == [MessageFrame("kvh", "=r", None, {"messages_per_minute": 600})]


def test_commands_not_understood():
    frames, dec = decode(b"=h,1\r=b,19\r=r,01\r=r,60000\r=b,48\r")
    assert frames == [MessageFrame("kvh", "=b", None, {"baud": 4800})]
    assert dec.stats.unknown_messages == 1 and dec.stats.counters == {"bad_fields": 1}
    assert dec.stats.bytes_discarded == len(b"=r,01\r=r,60000\r")


@pytest.mark.parametrize("frame", [MessageFrame("kvh", "=b", None, {"baud": 19200}),
                                   MessageFrame("kvh", "=r", None, {"messages_per_minute": -1}),
                                   MessageFrame("kvh", "=t", None, {"output": "binary"}),
                                   MessageFrame("kvh", "ID", None),
                                   HeadingFrame("kvh", "HDM", None, math.nan),
                                   HeadingFrame("kvh", "HDG", None, 0.0, deviation=math.radians(1e4)),
                                   HeadingFrame("kvh", "HDG", None, 0.0, deviation=0.1, extra={"fields": 1})])
def test_encode_refuses(frame):
    with pytest.raises(ValueError):
        encode(frame)


def test_proprietary_heading():
    (f,), _ = decode(b"%012.3\r\n")
    assert f == HeadingFrame("kvh", "%", None, math.radians(12.3))
    assert encode(f) == b"%012.3\r\n"
    assert decode(b"%12.3\r\n%999.9\r\n")[0] == []


def test_registry_builds_this_decoder():
    dev = registry.get("kvh")
    dec = dev.decoder()
    assert isinstance(dec, Decoder) and dec.baud == 4800
    assert dev.encode(HeadingFrame("kvh", "HDM", None, math.radians(123.4))) == b"$HCHDM,123.4,M*2D\r\n"


# -- streams: split invariance and corruption ---------------------------------------------------------
def device_packets(rng: random.Random, n: int) -> list[bytes]:
    """What a compass sends: headings in several spellings, now and then a ``>`` reply."""
    out = []
    for _ in range(n):
        r = rng.random()
        deg = rng.randrange(3600) / 10
        if r < 0.15:
            out.append(b">")
        elif r < 0.5:
            out.append(nmea_bytes(f"HCHDM,{deg:05.1f},M"))
        elif r < 0.7:
            out.append(nmea_bytes(f"HCHDT,{deg:.1f},T,"))
        else:
            dev, var = rng.randrange(100) / 10, rng.randrange(200) / 10
            out.append(nmea_bytes(f"HCHDG,{deg:05.1f},{dev},E,{var},W"))
    return out


def test_split_invariant_both_directions():
    rng = random.Random(1)
    host = [b"=b,96\r", b"=t,0\r", b"=r,600\r\n", b"%123.4\r\n", b"%000.0"]
    data = b"".join(device_packets(rng, 40) + host + device_packets(rng, 10))
    whole, dec = decode_all(lambda: Decoder(replies=True), data)
    assert len(whole) == 55 and dec.stats.bytes_discarded == 0
    check_split_invariant(lambda: Decoder(replies=True), data, rng)
    check_split_invariant(Decoder, data, rng)


@pytest.mark.parametrize("seed", range(12))
def test_corruption(seed):
    packets = [p for p in device_packets(random.Random(seed), 170) if p != b">"]
    check_corruption(Decoder, packets, seed)


def test_corruption_with_replies():
    """With ``>`` replies in the stream the sentences keep every guarantee of ``check_corruption``. The
    replies cannot: one unchecked byte with line noise on both sides is indistinguishable from noise,
    so for them the count of lost plus invented replies is bounded (0.35 % measured on these seeds)."""
    sent_replies = wrong_replies = 0
    for seed in range(12):
        packets = device_packets(random.Random(seed), 150)
        rng = random.Random(seed)
        stream, intact = corrupt(packets, rng)
        got, dec = decode_all(lambda: Decoder(replies=True), stream, rng.sample(range(1, len(stream)), 50))
        sent = [repr(decode(p, replies=True)[0][0]) for p in packets]
        headings = Counter(repr(f) for f in got if isinstance(f, HeadingFrame))
        wanted = Counter(k for k in sent if k.startswith("HeadingFrame"))
        assert not headings - wanted, f"seed {seed}: sentences that were never sent"
        assert not Counter(sent[k] for k in intact if packets[k] != b">") - headings, f"seed {seed}: lost"
        replies = sum(isinstance(f, MessageFrame) for f in got)
        sent_replies += packets.count(b">")
        wrong_replies += max(0, sum(packets[k] == b">" for k in intact) - replies)
        wrong_replies += max(0, replies - packets.count(b">"))
        assert dec.stats.frames == len(got) and dec.stats.bytes_in == len(stream)
    assert wrong_replies <= 0.02 * sent_replies


def test_resync_without_checksums():
    frames, dec = decode(b"\x00\xff$HC$HCHDM,123.4,M\r\n$HCHDT,001.0,T\r\n", require_checksum=False)
    assert [(f.kind, round(math.degrees(f.heading), 1)) for f in frames] == [("HDM", 123.4), ("HDT", 1.0)]
    assert dec.stats.bytes_discarded == 5


# -- property round trips -----------------------------------------------------------------------------
def _number(deg_tenths: int, digits: int, decimals: int) -> str:
    if decimals == 0:
        return f"{deg_tenths // 10:0{digits}d}"
    return f"{deg_tenths // 10:0{digits}d}.{deg_tenths % 10}"


numbers = st.builds(_number, st.integers(0, 3600), st.integers(1, 3), st.integers(0, 1))
angles = st.one_of(st.just(("", "")), st.tuples(
    st.builds(_number, st.integers(0, 9999), st.integers(1, 3), st.integers(0, 1)), st.sampled_from("EW")))


@st.composite
def bodies(draw) -> str:
    talker = draw(st.sampled_from(["HC", "HE", "II"]))
    kind = draw(st.sampled_from(["HDM", "HDT", "HDG"]))
    fields = [draw(numbers)]
    if kind == "HDG":
        fields += [*draw(angles), *draw(angles)]
        while fields[-1] == "" and draw(st.booleans()):
            fields.pop()
    else:
        fields.append("M" if kind == "HDM" else "T")
    fields += [""] * draw(st.integers(0, 2))
    return f"{talker}{kind}," + ",".join(fields)


@given(bodies(), st.sampled_from(["%02X", ""]))
def test_property_bytes_frame_bytes(body, check):
    raw = nmea_bytes(body, check)
    (frame,), _ = decode(raw, require_checksum=bool(check))
    assert encode(frame) == raw
    (again,), _ = decode(encode(frame), require_checksum=bool(check))
    assert again == frame


@given(st.integers(0, 3599), st.sampled_from(["HDM", "HDT", "HDG", "%"]),
       st.one_of(st.none(), st.integers(-1800, 1800)), st.one_of(st.none(), st.integers(-1800, 1800)))
def test_property_frame_bytes_frame(tenths, kind, dev, var):
    hdg = kind == "HDG"
    frame = HeadingFrame("kvh", kind, None, math.radians(tenths / 10), kind == "HDT",
                         math.radians(dev / 10) if hdg and dev is not None else None,
                         math.radians(var / 10) if hdg and var is not None else None)
    (back,), _ = decode(encode(frame))
    assert back.heading == pytest.approx(frame.heading, abs=1e-12)
    assert (back.deviation, back.variation) == pytest.approx((frame.deviation, frame.variation), abs=1e-12)
    assert (back.kind, back.true) == (frame.kind, frame.true)
    assert encode(back) == encode(frame)


@given(st.floats(-20.0, 20.0))
def test_property_any_heading_sent_to_a_tenth(rad):
    (back,), _ = decode(encode(HeadingFrame("kvh", "HDM", None, rad)))
    err = math.degrees(back.heading - rad) % 360.0
    assert min(err, 360.0 - err) <= 0.05 + 1e-9
