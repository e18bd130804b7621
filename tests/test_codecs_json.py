"""A frame's JSON message (``codecs.frame_json``, what ``/{device}/messages`` carries) against
``json.dumps(frame_to_dict(frame))``: the same bytes for every frame, the J1939 decoder's
``MessageFrame`` written straight from its fields and anything else through the dict."""

from __future__ import annotations

import json
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.frames import GpsFrame, MessageFrame, frame_to_dict
from drivers.j1939 import Decoder as J1939Decoder
from tools.capture.codecs import can_message, frame_json

FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                  st.sampled_from([0.0, -0.0, math.nan, -math.nan, math.inf, -math.inf, 1e-320, 1e300]))
PLAIN = st.one_of(FLOAT, st.integers(-(2**70), 2**70), st.booleans(), st.none(), st.text(max_size=8))
VALUE = st.one_of(PLAIN, st.tuples(FLOAT, FLOAT), st.lists(PLAIN, max_size=3),
                  st.dictionaries(st.text(max_size=3), PLAIN, max_size=2), st.binary(max_size=4))
KEY = st.one_of(st.text(max_size=10), st.sampled_from(["wheel_speed", "a\"b", "\u00e9\u4e2d", "\x00"]))


@settings(max_examples=400, deadline=None)
@given(device=st.text(max_size=12), kind=st.text(max_size=8), t=st.one_of(st.none(), FLOAT),
       fields=st.one_of(st.dictionaries(KEY, PLAIN, max_size=5), st.dictionaries(KEY, VALUE, max_size=4),
                        st.dictionaries(st.integers(0, 3), PLAIN, max_size=2)))
def test_property_message_json_is_json_dumps_of_the_dict(device, kind, t, fields):
    f = MessageFrame(device, kind, t, fields)
    assert frame_json(f) == json.dumps(frame_to_dict(f)).encode()
    assert frame_json(f) == json.dumps(frame_to_dict(f)).encode()  # the cached head, again


def test_other_frames_and_the_decoders_own_messages():
    gps = GpsFrame("superstar2", "ss2-20", 1.5, None, None, None, mode="no-fix", sats=3)
    assert frame_json(gps) == json.dumps(frame_to_dict(gps)).encode()
    dec = J1939Decoder()
    frames = [f for i in range(200)
              for f in dec.feed_message(can_message(0.01 * i, b"18FEF10B#00%02X3C0000000000" % i))]
    assert frames and all(type(f) is MessageFrame for f in frames), "the decoder gave wheel speeds"
    for f in frames:
        assert frame_json(f) == json.dumps(frame_to_dict(f)).encode()
