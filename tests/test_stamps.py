"""Stamps when bytes come faster than the configured baud (a pty, a USB adapter, ``socket://``, the wrong
``--imu-baud``): no stamp is later than the read that delivered its byte, the capture keeps each read's
delivery time so that a batch decode gives the live frames, and a baud that the arrivals contradict is
reported once. Timing is asserted only with wide margins.
"""

from __future__ import annotations

import queue
import subprocess
import threading
import time

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import imu440
from drivers.frames import ImuFrame
from drivers.ports import RATE_WINDOW, LineRateCheck, TimedReader
from hil.vserial import PtyPair, start_paced_writer
from tests import test_logger as logger
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter
from tools.logger.port_readers import SerialReader

S1 = 31  # bytes of one S1 packet


class FakeClock:
    """A clock the test moves by hand."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def loop_port(baud: int = 9600) -> serial.SerialBase:
    return serial.serial_for_url("loop://", baudrate=baud, timeout=0)  # an empty read returns at once


# -- TimedReader ------------------------------------------------------------------------------------------
def test_bytes_faster_than_the_baud_are_never_stamped_after_their_read():
    """31-byte packets every 10 ms at 9600 baud (32 ms of line each): the line-time bound alone put the
    fifth packet 80 ms ahead of the clock; held to the reads, each stamp is the previous read's end."""
    clock = FakeClock()
    port = loop_port()
    reader = TimedReader(port, 9600, clock=clock)
    stamps = []
    for k in range(1, 6):
        port.write(b"x" * S1)
        clock.t = 0.010 * k
        data, t, t_read = reader.receive()
        assert len(data) == S1 and t_read == clock.t
        stamps.append(t)
    assert stamps == pytest.approx([0.0, 0.010, 0.020, 0.030, 0.040])
    port.write(b"y" * 10)
    clock.t = 1.0  # a read long after: read time minus line time again
    data, t = reader.read()
    assert data == b"y" * 10 and t == pytest.approx(1.0 - 10 * 10 / 9600)


def test_a_port_found_empty_bounds_the_next_stamp():
    clock = FakeClock()
    port = loop_port()
    reader = TimedReader(port, 9600, clock=clock)
    clock.t = 5.0
    assert reader.receive() == (b"", 5.0, 5.0)  # found empty at 5 s: nothing read later came before
    port.write(b"z" * 96)
    clock.t = 5.02
    data, t, t_read = reader.receive()
    assert len(data) == 96 and t == 5.0 and t_read == 5.02


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 600), st.floats(0.0, 0.2)), min_size=1, max_size=60),
       st.sampled_from([4800, 9600, 19200, 115200]))
def test_stamps_never_decrease_and_never_pass_their_read(reads, baud):
    """Any read sizes (0: the port found empty) at any spacing: stamps in order, none after its read,
    none before the port was last found empty."""
    clock = FakeClock(100.0)
    port = loop_port(baud)
    reader = TimedReader(port, baud, clock=clock)
    last_t, found_empty = -1.0, clock.t
    for n, dt in reads:
        if n:
            port.write(bytes(n))
        clock.t += dt
        data, t, t_read = reader.receive()
        assert len(data) == n and t_read == clock.t
        assert found_empty <= t <= t_read and t >= last_t
        last_t = t
        if n == 0:
            found_empty = t_read


# -- the decoder's spread ---------------------------------------------------------------------------------
def _s1(k: int) -> bytes:
    return imu440.encode(ImuFrame("imu440", "S1", None, (0.1, 0.2, -9.8), (0.01, 0.0, 0.0), temperature=25.0,
                                  rate_temperature=(25.0, 25.0, 25.0), seq=k))


def test_without_a_delivery_time_the_spread_is_the_bauds():
    stream_ = b"".join(_s1(k) for k in range(4))
    frames = imu440.Decoder(9600).feed(stream_, 2.0)
    assert [f.t for f in frames] == [2.0 + k * S1 * 10 / 9600 for k in range(4)]
    # a delivery time the line time fits in changes nothing
    again = imu440.Decoder(9600).feed(stream_, 2.0, 2.0 + len(stream_) * 10 / 9600)
    assert [f.t for f in again] == [f.t for f in frames]


def test_a_read_delivered_before_its_line_time_spreads_its_bytes_up_to_the_delivery():
    stream_ = b"".join(_s1(k) for k in range(4))  # 129 ms of line at 9600 baud, delivered in 20 ms
    frames = imu440.Decoder(9600).feed(stream_, 2.0, 2.02)
    assert [f.t for f in frames] == pytest.approx([2.0, 2.005, 2.010, 2.015])


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(1, 80), min_size=1, max_size=30),
       st.lists(st.floats(0.0, 0.05), min_size=1, max_size=30))
def test_frames_are_never_stamped_after_the_read_that_delivered_their_first_byte(cuts, gaps):
    """Reads of any size, each delivered any time after its first byte, the next read's first byte as
    early as TimedReader may stamp it (when this read's bytes were through the line, or its delivery if
    that came first): frames in order, each no later than the delivery of the read that holds its
    first byte."""
    data = b"".join(_s1(k) for k in range(12))
    dec = imu440.Decoder(9600)
    frames, reads = [], []  # reads: (first offset, end offset, delivery time)
    pos, t, k = 0, 0.0, 0
    while pos < len(data):
        n, t_end = cuts[k % len(cuts)], t + gaps[k % len(gaps)]
        frames += dec.feed(data[pos:pos + n], t, t_end)
        reads.append((pos, pos + n, t_end))
        pos, t, k = pos + n, min(t + n * 10 / 9600, t_end), k + 1
    assert [f.seq for f in frames] == list(range(12))
    times = [f.t for f in frames]
    assert times == sorted(times)
    for j, f in enumerate(frames):
        delivered = next(t_end for a, b, t_end in reads if a <= j * S1 < b)
        assert f.t <= delivered + 1e-12


# -- the capture keeps the delivery time ------------------------------------------------------------------
def test_capture_keeps_the_delivery_time_and_decodes_with_it(tmp_path):
    stream_ = b"".join(_s1(k) for k in range(4))
    path = tmp_path / "x.mcap"
    with CaptureWriter(path, {"devices": {"imu440": {"baud": 9600}}}, origin_ns=10**18) as w:
        w.raw("imu440", 2.0, stream_[:70], 2.02)
        w.raw("imu440", 2.02, stream_[70:], 2.02)  # delivered the moment its first byte came
        w.raw("kvh", 3.0, b"$HCHDM,001.0,M*00\r\n")  # no delivery time known
    live = imu440.Decoder(9600)
    expected = live.feed(stream_[:70], 2.0, 2.02) + live.feed(stream_[70:], 2.02, 2.02) + live.finish()
    with Capture(path) as c:
        reads = list(c.reads("imu440"))
        assert [(t, t_read) for t, t_read, _ in reads] == [(2.0, pytest.approx(2.02, abs=1e-9)),
                                                           (2.02, pytest.approx(2.02, abs=2e-9))]
        assert [(t, d) for t, _, d in reads] == list(c.raw("imu440"))
        assert list(c.reads("kvh")) == [(3.0, None, b"$HCHDM,001.0,M*00\r\n")]
        batch = list(c.frames(["imu440"]))
    assert [f.seq for f in batch] == [f.seq for f in expected] == [0, 1, 2, 3]
    assert [f.t for f in batch] == pytest.approx([f.t for f in expected], abs=2e-9)
    assert max(f.t for f in batch) <= 2.02 + 1e-9


def test_convert_of_a_capture_keeps_the_delivery_times(tmp_path):
    stream_ = b"".join(_s1(k) for k in range(6))
    src, dst = tmp_path / "live.mcap", tmp_path / "again.mcap"
    with CaptureWriter(src, {"devices": {"imu440": {"baud": 9600}}}, origin_ns=10**18) as w:
        for k in range(3):
            w.raw("imu440", 1.0 + 0.02 * k, stream_[62 * k:62 * (k + 1)], 1.02 + 0.02 * k)
    r = subprocess.run([*logger.NAVHIL, "convert", str(src), "-o", str(dst), "--no-progress"],
                       cwd=logger.ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with Capture(src) as a, Capture(dst) as b:
        assert list(b.reads("imu440")) == list(a.reads("imu440"))
        assert [(f.seq, f.t) for f in b.frames()] == [(f.seq, f.t) for f in a.frames()]
        assert [m.seq for _, m in b.decoded("/imu")] == list(range(6))
        assert max(f.t for f in b.frames()) <= 1.06


# -- the reader thread reports a baud the arrivals contradict ----------------------------------------------
def _overruns(baud: int, write_baud: int, packets: int, rate_hz: float) -> tuple[list, list]:
    """A SerialReader at ``baud`` (no setup) on a pty whose writer paces ``packets`` S1 packets at
    ``rate_hz`` at its own ``write_baud``; returns (its overrun items, its raw items)."""
    q: queue.SimpleQueue = queue.SimpleQueue()
    stop = threading.Event()
    with PtyPair() as pty:
        reader = SerialReader("imu440", pty.path, baud, 100.0, q, stop, setup=False)
        reader.start()
        times = [k / rate_hz for k in range(packets)]
        writer = start_paced_writer(pty.master, times, [_s1(k) for k in range(packets)], write_baud,
                                    time.monotonic() + 0.2)
        writer.join(60)
        time.sleep(0.3)
        stop.set()
        reader.join(5)
    items = []
    while True:
        try:
            items.append(q.get_nowait())
        except queue.Empty:
            break
    return [i for i in items if i[0] == "overrun"], [i for i in items if i[0] == "raw"]


def test_reader_reports_bytes_faster_than_its_baud_once():
    """100 Hz of S1 (3100 B/s) on a pty, the reader told 9600 baud (960 B/s): one report, and every read
    stamped no later than its delivery."""
    overruns, raw = _overruns(9600, 115200, 300, 100.0)
    assert len(overruns) == 1
    [(_, device, _, over)] = overruns
    assert device == "imu440" and over.baud == 9600 and over.seconds >= RATE_WINDOW
    assert over.n_bytes > 1.5 * over.capacity and "faster than its line rate" in over.text(device)
    stamps = [(t, t_read) for _, _, t, (_, t_read) in raw]
    assert all(t <= t_read for t, t_read in stamps)
    assert [t for t, _ in stamps] == sorted(t for t, _ in stamps)
    assert b"".join(d for _, _, _, (d, _) in raw) == b"".join(_s1(k) for k in range(300))


def test_reader_at_the_right_baud_with_the_line_nearly_full_reports_nothing():
    """30 S1 a second at 9600 baud fill 97 % of the line, paced as a UART sends them: never too fast."""
    overruns, raw = _overruns(9600, 9600, 90, 30.0)
    assert overruns == [] and sum(len(d) for _, _, _, (d, _) in raw) == 90 * S1


def test_rate_check_needs_a_window_of_reads():
    clock = FakeClock()
    port = loop_port()
    reader = TimedReader(port, 9600, clock=clock)
    check = LineRateCheck(reader)
    port.write(bytes(4000))  # far more than 960 B/s ...
    clock.t = 0.5
    reader.receive()
    assert check.check(clock.t) is None  # ... but half a second is too short to judge
    port.write(bytes(100))
    clock.t = 1.2
    reader.receive()
    over = check.check(clock.t)
    assert over is not None and over.n_bytes == 4100 and over.capacity == 1152


# -- the logger ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("baud", [9600, 115200])
def test_logger_at_a_baud_slower_than_the_bytes_keeps_the_drives_span(tmp_path, baud):
    """The IMU-440's 100 Hz at its 115200 pace, the logger told ``--imu-baud 9600 --no-setup``: 5 s stay
    5 s (they became 16 s: each packet's 32 ms of line at 9600 added up), no stamp after the read that
    delivered it, the batch decode gives the live /imu, and the baud is reported once. At the right
    baud nothing is reported."""
    port = logger.Port(tmp_path / "imu440")
    out = tmp_path / "drive.mcap"
    times, chunks = logger.stream("imu440", 0.0, 5.0)
    try:
        proc = logger.start_logger({"imu440": port}, out, "--method", "none", "--no-setup",
                                   "--imu-baud", str(baud))
        t0, [writer] = logger.write_streams({"imu440": port}, {"imu440": (times, chunks)})
        writer.join(30)
        logger.wait_drained(port)
        rc, err = logger.stop_logger(proc)
        t_exit = time.monotonic()
    finally:
        port.close()
    assert rc == 0, err
    with Capture(out) as c:
        assert c.devices["imu440"]["baud"] == baud
        reads = list(c.reads("imu440"))
        assert b"".join(d for _, _, d in reads) == b"".join(chunks)
        live = [(m.timestamp.seconds * 10**9 + m.timestamp.nanos - c.origin_ns) / 1e9
                for _, m in c.decoded("/imu")]
        batch = [f.t for f in c.frames() if isinstance(f, ImuFrame)]
        diag = [m.message for _, m in c.decoded("/diagnostics")]
    assert len(live) == len(chunks)
    assert batch == pytest.approx(live, abs=2e-9)
    assert live == sorted(live)
    assert live[-1] - live[0] == pytest.approx(times[-1] - times[0], abs=0.5)
    assert reads[-1][1] < t_exit  # no stamp, no delivery time after the logger had gone
    # each packet is stamped after it was due (wide margin: the reader found the port empty before it)
    # and no later than the read that delivered its first byte
    assert all(t >= t0 + due - 0.1 for t, due in zip(live, times, strict=True))
    assert all(t_read is not None and t <= t_read for t, t_read, _ in reads)
    starts = [sum(len(b) for b in chunks[:k]) for k in range(len(chunks))]
    ends, pos = [], 0
    for _, t_read, d in reads:
        ends.append((pos, pos + len(d), t_read))
        pos += len(d)
    for t, first in zip(live, starts, strict=True):
        t_read = next(te for a, b, te in ends if a <= first < b)
        assert t <= t_read + 1e-9
    warned = [m for m in diag if "faster than its line rate" in m]
    said = [line for line in err.splitlines() if "faster than its line rate" in line]
    if baud == 9600:
        assert len(warned) == 1 and warned[0].startswith("imu440: ") and "that 9600 baud carries" in warned[0]
        assert len(said) == 1 and said[0] == f"navhil log: {warned[0]}"
    else:
        assert warned == [] and said == []
