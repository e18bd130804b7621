"""The codec's own id unpacking gives cantools' results for every 29-bit id: the fields, the source
address and the PGN (PDU1 drops the destination byte, PDU2 keeps its group extension, both data page
bits kept), and cantools' error for an id that is not 29 bits."""

from __future__ import annotations

import random

import pytest
from cantools.j1939 import Error, frame_id_unpack, pgn_from_frame_id

from drivers.j1939 import codec

EDGES = [0, 1, 0xFF, 0x100, 0x1FFFFFFF, 0x1FFFFF00, 0x00EF0000, 0x00F00000, 0x00EFFF80, 0x00F0FF80,
         0x01EFFF80, 0x01F0FF80, 0x02EFFF80, 0x02F0FF80, 0x03FFFFFF, 0x04000000, 0x1C000000, 0x18FEF100,
         0x0CF00400, 0x18EAFF00, 0x10F01A80, 0x0CF02A80, 0x0CF02D80]
for pf in (0, 1, 0xEE, 0xEF, 0xF0, 0xF1, 0xFE, 0xFF):  # either side of the PDU1 / PDU2 rule
    for dp in range(4):  # reserved and data page bits
        for ps in (0, 0x7F, 0xFF):
            EDGES.append((7 << 26) | (dp << 24) | (pf << 16) | (ps << 8) | 0xA5)


def _ids():
    rng = random.Random(1939)
    return EDGES + [rng.getrandbits(29) for _ in range(20000)]


def test_every_id_unpacks_as_cantools_unpacks_it():
    for fid in _ids():
        want = frame_id_unpack(fid)
        assert codec.unpack_id(fid) == want, hex(fid)
        assert codec.source_of(fid) == want.source_address, hex(fid)
        assert codec.pgn_of(fid) == pgn_from_frame_id(fid), hex(fid)


@pytest.mark.parametrize("fid", [-1, 0x20000000, 0x3FFFFFFF, 0xFFFFFFFF, 0x20000000 | 0x0CF02A80])
def test_an_id_beyond_29_bits_is_cantools_error(fid):
    with pytest.raises(Error) as want:
        frame_id_unpack(fid)
    for f in (codec.unpack_id, codec.source_of, codec.pgn_of):
        with pytest.raises(Error) as got:
            f(fid)
        assert str(got.value) == str(want.value)


def test_decoded_frames_name_the_node_they_came_from():
    """Through the decoder: each sample's two messages from a node give one frame named for that node."""
    from drivers.frames import ImuFrame

    f = ImuFrame("imu440", "S1", 1.0, (0.1, 0.2, 9.8), (0.01, 0.02, 0.03))
    d = codec.Decoder()
    got = []
    for sa in (0x00, 0x81, 0xFE, 0xFF):
        for m in codec.imu_messages(f, source=sa):
            got += d.feed_message(m)
    assert [g.device for g in got] == ["j1939:0x00", "j1939:0x81", "j1939:0xfe", "j1939:0xff"]
