"""The J1939 ids the codec sends: kept once computed per parameter group, priority and source, and
always the id cantools packs for them (a cache keyed wrongly would send one node's id for another)."""

from __future__ import annotations

from cantools.j1939 import frame_id_pack, frame_id_unpack, pgn_unpack

from drivers.frames import ImuFrame
from drivers.j1939 import codec
from drivers.j1939.pgns import PGNS


def test_every_group_from_every_source_gets_its_own_packed_id():
    for source in (0x00, 0x80, 0x90, 0xFE, 0x80):  # 0x80 again: from the cache the second time
        for p in PGNS:
            reserved, data_page, pdu_format, pdu_specific = pgn_unpack(p.pgn)
            want = frame_id_pack(p.priority, reserved, data_page, pdu_format, pdu_specific, source)
            assert codec.frame_id(p, source) == want
            assert frame_id_unpack(codec.frame_id(p, source)).source_address == source


def test_an_imu_sample_from_two_nodes_goes_out_under_each_ones_address():
    f = ImuFrame("imu440", "S1", 1.0, (0.1, 0.2, 9.8), (0.01, 0.02, 0.03))
    a = codec.imu_messages(f, source=0x81)
    b = codec.imu_messages(f, source=0x82)
    assert [frame_id_unpack(m.arbitration_id).source_address for m in a + b] == [0x81, 0x81, 0x82, 0x82]
    assert [m.data for m in a] == [m.data for m in b]
