"""timing.compare on constructed receptions with known losses, copies, damage and delays."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import imu440, kvh
from drivers.frames import HeadingFrame
from hil.timing import RIG_BAUDS, compare, decode, rig_schedule, table

SCHED = rig_schedule(1.0)
IMU = SCHED["imu440"]
BT = 10.0 / RIG_BAUDS["imu440"]  # s a byte


def _report(sent: list[tuple[float, bytes]], got: list[tuple[float, object]], device: str = "imu440") -> dict:
    return compare({device: sent}, {device: got}, RIG_BAUDS)["devices"][device]


def test_a_perfect_reception() -> None:
    r = compare(SCHED, SCHED, RIG_BAUDS)
    assert set(r) == {"devices"} and set(r["devices"]) == {"imu440", "superstar2", "kvh"}
    for name, d in r["devices"].items():
        n = len(SCHED[name])
        assert d == {"sent": n, "received": n, "lost": 0, "duplicated": 0, "altered": 0,
                     "error_us": {"p50": 0.0, "p99": 0.0, "max": 0.0}}


def test_lost_duplicated_altered_counted() -> None:
    got = list(IMU)
    del got[10]  # lost
    del got[40:43]  # three lost
    got.insert(20, got[19])  # a copy right after its original
    got.insert(70, got[5])  # a copy of an old packet
    damaged = bytearray(got[30][1])
    damaged[10] ^= 0x01  # fails the CRC: the decoder drops it, so it is lost
    got[30] = (got[30][0], bytes(damaged))
    t, _ = got[50]
    got[50] = (t, imu440.packet("S1", bytes(24)))  # a valid packet that was never sent: altered
    d = _report(IMU, got)
    # the packet at the place of the altered one is not lost as well
    assert (d["sent"], d["lost"], d["duplicated"], d["altered"]) == (100, 4 + 1, 2, 1)
    assert d["received"] == 100 - 4 + 2 - 1
    assert d["error_us"]["max"] == 0.0


def test_arrival_error_percentiles() -> None:
    delays = [100e-6] * 98 + [400e-6, 2e-3]  # s
    got = [(t + dt, data) for (t, data), dt in zip(IMU, delays, strict=True)]
    e = _report(IMU, got)["error_us"]
    assert e["p50"] == pytest.approx(100.0, abs=0.1)
    assert e["max"] == pytest.approx(2000.0, abs=0.1)
    assert 400.0 <= e["p99"] <= 2000.0


def test_early_arrivals_count_as_error_too() -> None:
    got = [(t - 300e-6, data) for t, data in IMU]
    assert _report(IMU, got)["error_us"]["p50"] == pytest.approx(300.0, abs=0.1)


def test_identical_frames_repeat_without_confusion() -> None:
    # a compass at rest sends the same sentence every time: one missing is lost, one extra duplicated
    same = kvh.encode(HeadingFrame("kvh", "HDM", None, 1.0))
    sent = [(0.1 * k, same) for k in range(3000)]
    assert _report(sent, sent[:1000] + sent[1003:], "kvh")["lost"] == 3
    d = _report(sent, [*sent[:10], sent[9], *sent[10:]], "kvh")
    assert (d["lost"], d["duplicated"], d["altered"]) == (0, 1, 0)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_sparse_losses_and_copies_are_counted_exactly(data: st.DataObject) -> None:
    # places at least two packets apart, so that each change reads one way only
    places = sorted(data.draw(st.sets(st.integers(0, 49), max_size=12)))
    places = [p for n, p in enumerate(places) if n == 0 or p - places[n - 1] >= 2]
    kinds = {p: data.draw(st.sampled_from(["lose", "copy", "alter"])) for p in places}
    got = []
    for k, (t, packet) in enumerate(IMU[:50]):
        kind = kinds.get(k)
        if kind == "alter":
            got.append((t, imu440.packet("S1", bytes([k]) * 24)))
        elif kind != "lose":
            got.append((t, packet))
        if kind == "copy":
            got.append((t, packet))
    d = _report(IMU[:50], got)
    want = [sum(1 for v in kinds.values() if v == kind) for kind in ("lose", "copy", "alter")]
    assert [d["lost"], d["duplicated"], d["altered"]] == want


def test_nothing_received() -> None:
    d = _report(IMU, [])
    assert (d["received"], d["lost"]) == (0, 100)
    assert d["error_us"] == {"p50": None, "p99": None, "max": None}
    assert "imu440" in table({"devices": {"imu440": d}})


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_reads_split_anywhere_give_the_same_frames_and_times(data: st.DataObject) -> None:
    # a reader sees each packet in pieces; each piece stamped with its first byte's line time
    reads = []
    for t, packet in IMU[:20]:
        cuts = sorted(data.draw(st.sets(st.integers(1, len(packet) - 1), max_size=4)))
        for a, b in zip([0, *cuts], [*cuts, len(packet)], strict=True):
            reads.append((t + a * BT, packet[a:b]))
    d = _report(IMU[:20], reads)
    assert (d["received"], d["lost"], d["duplicated"], d["altered"]) == (20, 0, 0, 0)
    assert d["error_us"]["max"] < 0.01


def test_decoded_frames_and_can_messages_compare_too() -> None:
    frames = decode("imu440", IMU)
    assert len(frames) == 100 and frames[3].t == IMU[3][0]
    assert _report(IMU, frames[:-1])["lost"] == 1
    msgs = [(0.01 * k, can.Message(arbitration_id=0x0CF02A80, data=bytes([k, 1, 2]))) for k in range(10)]
    got = [(t + 50e-6, m) for t, m in msgs[:4] + msgs[5:]]
    got.insert(2, got[1])
    d = compare({"can": msgs}, {"can": got})["devices"]["can"]
    assert (d["sent"], d["received"], d["lost"], d["duplicated"], d["altered"]) == (10, 10, 1, 1, 0)
    assert d["error_us"]["p50"] == pytest.approx(50.0, abs=0.1)
