"""Replay in its own process into a reader in another: every frame bit-exact, on an absolute schedule, at a
speed factor, looped, stopped; CAN logs onto the slcan link.

Timing is asserted only with margins many times what this machine shows (benchmarks/replay_timing.py
measures it), widened under CI as python-can's test_message_sync does.
"""

from __future__ import annotations

import os
import select
import shutil
import subprocess
import time
from pathlib import Path

import can
import numpy as np
import pytest

from drivers.frames import ImuFrame
from drivers.j1939 import imu_messages
from hil import replay, timing
from hil.canlink import SlcanHub
from hil.replay import STOP_POLL
from hil.timing import RIG_BAUDS, CanSource, SerialSource, rig_schedule
from hil.vserial import PtyPair, line_slices

SCALE = 1.5 if os.environ.get("CI") else 1.0
MARGIN = 0.02 * SCALE  # s: arrival against schedule; p99 here is 0.2-0.3 ms idle or real-time, 10 ms busy


def _run(schedules: dict[str, timing.Schedule], per_port_reader: bool = False,
         **kwargs: object) -> tuple[replay.ReplayResult, dict]:
    """Replay ``schedules`` (one pty per device) and record them in another process."""
    ptys = {name: PtyPair() for name in schedules}
    try:
        tracks = [replay.SerialTrack(n, ptys[n].master, s, RIG_BAUDS[n]) for n, s in schedules.items()]
        with timing.record({n: SerialSource(p.path, RIG_BAUDS[n]) for n, p in ptys.items()},
                           until=time.monotonic() + 30, per_port=per_port_reader) as rec:
            handle = replay.start(tracks, **kwargs)
            result = handle.wait(30)
            time.sleep(0.05)  # the last bytes reach the reader
            rec.stop()
            got = rec.wait(10)
    finally:
        for p in ptys.values():
            p.close()
    return result, got


def _arrivals(got: list[tuple[float, bytes]], name: str) -> np.ndarray:
    return np.array([f.t for f in timing.decode(name, got, RIG_BAUDS[name])])


@pytest.mark.parametrize("per_port", [False, True])
def test_every_frame_arrives_bit_exact_and_on_time(per_port: bool) -> None:
    sched = rig_schedule(2.0)
    result, got = _run(sched, per_port_reader=per_port, per_port=per_port)
    report = timing.compare({n: result.schedule(n) for n in sched}, got, RIG_BAUDS)
    for name, s in sched.items():
        assert b"".join(d for _, d in got[name]) == b"".join(d for _, d in s)
        d = report["devices"][name]
        counts = (d["sent"], d["received"], d["lost"], d["duplicated"], d["altered"])
        assert counts == (len(s), len(s), 0, 0, 0)
        assert d["error_us"]["p50"] < MARGIN * 1e6
    assert not result.stopped
    assert list(result.tracks["imu440"].index) == list(range(len(sched["imu440"])))


def test_schedule_is_absolute_no_drift() -> None:
    # 300 packets: sleeping a period after each write would drift by its wake-up lateness each time
    # (0.1-0.2 ms here, 30-60 ms over the run); an absolute schedule keeps the last as close as the first.
    sched = {"imu440": rig_schedule(3.0)["imu440"]}
    result, got = _run(sched)
    due = result.t0 + np.array([t for t, _ in sched["imu440"]]) - result.origin
    err = _arrivals(got["imu440"], "imu440") - due
    assert len(err) == 300
    assert abs(np.median(err[-50:]) - np.median(err[:50])) < 0.002 * SCALE
    assert np.percentile(np.abs(err), 90) < MARGIN


def test_speed_factor_divides_intervals() -> None:
    sched = {"imu440": rig_schedule(2.0)["imu440"], "kvh": rig_schedule(2.0)["kvh"]}
    # at 2x an S1 packet (2.7 ms on the line) still fits its 5 ms; the KVH's 40 ms fit 50 ms
    result, got = _run(sched, speed=2.0)
    for name, s in sched.items():
        due = result.t0 + (np.array([t for t, _ in s]) - result.origin) / 2.0
        err = _arrivals(got[name], name) - due
        assert len(err) == len(s)
        assert np.percentile(np.abs(err), 90) < MARGIN, name
    span = _arrivals(got["imu440"], "imu440")
    assert 0.95 < span[-1] - span[0] < 1.04  # 1.99 s of schedule in about one second


def test_loops_repeat_the_schedule_shifted_by_its_span() -> None:
    sched = {"imu440": rig_schedule(0.5)["imu440"]}  # 50 packets, 10 ms apart: span 0.5 s
    result, got = _run(sched, loops=3)
    assert result.span == pytest.approx(0.5)
    assert b"".join(d for _, d in got["imu440"]) == b"".join(d for _, d in sched["imu440"]) * 3
    sent = result.tracks["imu440"]
    assert list(sent.loop) == [0] * 50 + [1] * 50 + [2] * 50
    arrivals = _arrivals(got["imu440"], "imu440")
    due = result.t0 + np.concatenate([np.arange(50) * 0.01 + k * 0.5 for k in range(3)])
    assert np.percentile(np.abs(arrivals - due), 90) < MARGIN


def test_forever_until_stopped() -> None:
    sched = rig_schedule(0.3)["imu440"]
    with PtyPair() as pty:
        with timing.record({"imu440": SerialSource(pty.path, 115200)}, until=time.monotonic() + 30) as rec:
            handle = replay.start([replay.SerialTrack("imu440", pty.master, sched, 115200)], loops=None)
            assert handle.end is None
            time.sleep(1.0)
            assert handle.running
            t_stop = time.monotonic()
            handle.stop()
            result = handle.wait(5)
            time.sleep(0.05)
            rec.stop()
            got = rec.wait(10)
    assert result.stopped and not handle.running
    n = len(result.tracks["imu440"].index)
    assert abs(n - 100 * (t_stop - result.t0)) < 5 + 100 * STOP_POLL  # 100 Hz until stopped, loops of 30
    assert max(result.tracks["imu440"].loop) >= 2
    data = b"".join(d for _, d in got["imu440"])
    assert data == b"".join(d for _, d in sched * 5)[:len(data)]
    assert len(data) // 31 in (n - 1, n)  # the packet being written when stop came may be cut


def test_real_time_priority() -> None:
    sched = {"imu440": rig_schedule(1.0)["imu440"]}
    try:
        result, got = _run(sched, realtime=10)
    except replay.ReplayError as e:
        if "cannot take real-time priority" not in str(e):
            raise
        pytest.skip(str(e).splitlines()[0])
    assert b"".join(d for _, d in got["imu440"]) == b"".join(d for _, d in sched["imu440"])
    late = result.tracks["imu440"].actual - result.tracks["imu440"].planned
    assert np.percentile(late, 50) < MARGIN


def test_a_reader_that_stops_reading_does_not_stall_the_replay() -> None:
    sched = rig_schedule(8.0)["imu440"]  # 24.8 kB: more than a pty holds
    with PtyPair() as pty:
        result = replay.replay([replay.SerialTrack("imu440", pty.master, sched, 115200)], speed=3.0)
        held = 0
        while select.select([pty.slave], [], [], 0)[0]:
            held += len(os.read(pty.slave, 65536))
    sent = result.tracks["imu440"]
    assert len(sent.index) == len(sched) and not result.stopped
    assert sent.dropped > 0
    assert held + sent.dropped == len(sched) * 31


@pytest.mark.skipif(shutil.which("socat") is None, reason="needs socat (Debian package socat)")
def test_replay_onto_a_device_path(tmp_path: Path) -> None:
    # both ends named, as a real USB serial port is: the replayer opens one end by its path
    a, b = tmp_path / "ttyA", tmp_path / "ttyB"
    socat = subprocess.Popen(["socat", f"pty,raw,echo=0,link={a}", f"pty,raw,echo=0,link={b}"])
    try:
        deadline = time.monotonic() + 5
        while not (a.exists() and b.exists()) and time.monotonic() < deadline:
            time.sleep(0.01)
        sched = rig_schedule(1.0)["kvh"]
        with timing.record({"kvh": SerialSource(str(b), 4800)}, until=time.monotonic() + 30) as rec:
            result = replay.replay([replay.SerialTrack("kvh", str(a), sched, 4800)])
            time.sleep(0.05)
            rec.stop()
            got = rec.wait(10)
    finally:
        socat.terminate()
        socat.wait(5)
    report = timing.compare({"kvh": result.schedule("kvh")}, got)["devices"]["kvh"]
    assert (report["sent"], report["received"], report["lost"]) == (10, 10, 0)


def _can_messages() -> list[can.Message]:
    out = []
    for k in range(40):
        f = ImuFrame("imu440", "S1", None, (0.1 * k, -0.2, 9.8), (0.01 * k, 0.0, -0.03))
        for m in imu_messages(f):
            m.timestamp = 1_700_000_000.0 + 0.01 * k
            out.append(m)
    out.append(can.Message(timestamp=1_700_000_000.45, arbitration_id=0x123, is_extended_id=False,
                           data=b"\x01\x02\x03"))
    return out


@pytest.mark.parametrize("suffix", [".blf", ".log", ".asc"])
def test_can_log_replays_onto_the_slcan_link(tmp_path: Path, suffix: str) -> None:
    sent = _can_messages()
    path = tmp_path / f"drive{suffix}"
    with can.Logger(path) as log:
        for m in sent:
            log.on_message_received(m)
    sched = replay.can_schedule(path)
    assert len(sched) == len(sent)
    with SlcanHub(2) as hub:
        with timing.record({"can": CanSource(hub.bus_kwargs(1))}, until=time.monotonic() + 30,
                           counts={"can": len(sent)}) as rec:
            result = replay.replay([replay.CanTrack("can", hub.bus_kwargs(0), sched)])
            got = rec.wait(10)["can"]
    assert len(got) == len(sent)
    for (_, g), m in zip(got, sent, strict=True):
        assert g.equals(m, timestamp_delta=None, check_channel=False, check_direction=False)
    report = timing.compare({"can": result.schedule("can")}, {"can": got})["devices"]["can"]
    assert (report["lost"], report["duplicated"], report["altered"]) == (0, 0, 0)
    assert report["error_us"]["p50"] < MARGIN * 1e6


def test_line_slices_leave_when_a_uart_would_have_sent_them() -> None:
    bt = 10 / 4800
    hdm = rig_schedule(1.0)["kvh"][0][1]  # 19 bytes, 39.6 ms on the line
    out = list(line_slices([(1.0, hdm), (1.01, hdm)], 4800))  # the second is due while the first is on
    assert b"".join(piece for _, piece, _ in out) == hdm * 2
    assert [len(piece) for _, piece, _ in out] == [1] * 38  # 2.1 ms a byte: longer than a slice
    assert out[0] == (pytest.approx(1.0 + bt), hdm[:1], 1.0)  # written once its last bit is out
    assert out[19][2] == pytest.approx(1.0 + 19 * bt)  # the second starts when the line is free
    assert [w is None for _, _, w in out].count(False) == 2
    fast = list(line_slices([(0.0, bytes(31))], 115200))
    assert [len(p) for _, p, _ in fast] == [3] * 10 + [1]  # 0.3 ms slices at 115200
    assert fast[-1][0] == pytest.approx(31 * 10 / 115200)


def test_line_load() -> None:
    imu = replay.SerialTrack("imu440", 0, rig_schedule(2.0)["imu440"], 115200)
    assert replay.line_load(imu) == pytest.approx(31 * 10 * 100 / 115200)
    assert replay.line_load(imu, speed=4.0) > 1.0  # the line cannot keep up: test_speed_factor uses 2
    assert replay.line_load(replay.SerialTrack("kvh", 0, [], 4800)) == 0.0


def test_refusals() -> None:
    with pytest.raises(ValueError, match="speed"):
        replay.start([], speed=0)
    with pytest.raises(ValueError, match="loops"):
        replay.start([], loops=0)
    with pytest.raises(ValueError, match="span"):
        replay.start([replay.SerialTrack("imu440", 0, [(0.0, b"x")], 115200)], loops=2)


def test_a_port_that_cannot_open_is_one_error() -> None:
    with pytest.raises(replay.ReplayError, match="cannot open /nonexistent/tty"):
        replay.start([replay.SerialTrack("imu440", "/nonexistent/tty", [(0.0, b"x")], 115200)])
