"""Ports: pyserial URLs and python-can bus specs open through one function each; reads are stamped
with the arrival time of their first byte."""

from __future__ import annotations

import os
import select
import socket
import threading
import time
import tty
from pathlib import Path

import can
import pytest

from drivers.imu440 import Decoder, packet
from drivers.ports import PortError, TimedReader, open_can, open_serial


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    yield master, os.ttyname(slave)
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


def _read_until(reader: TimedReader, n: int, deadline: float = 2.0) -> tuple[bytes, list[float]]:
    data, stamps = b"", []
    for chunk, t in reader.chunks(until=time.monotonic() + deadline):
        data += chunk
        stamps.append(t)
        if len(data) >= n:
            break
    return data, stamps


def test_pty_read_is_stamped_no_later_than_its_arrival(pty_pair) -> None:
    master, path = pty_pair
    port = open_serial(path, 115200)
    reader = TimedReader(port)
    reader.read()  # port found empty: nothing can have arrived before this
    before = time.monotonic()
    os.write(master, packet("PK") * 10)
    data, stamps = _read_until(reader, 70)
    after = time.monotonic()
    assert data == packet("PK") * 10
    assert before - 1e-3 <= stamps[0] <= after
    port.close()


def test_stamp_subtracts_line_time_at_the_baud(pty_pair) -> None:
    master, path = pty_pair
    port = open_serial(path, 9600)
    ticks = iter([0.0, 10.0, 10.0])  # empty read at 0 s, then a read returning at 10 s
    reader = TimedReader(port, 9600, clock=lambda: next(ticks))
    os.write(master, b"x" * 96)
    time.sleep(0.05)
    data, t = reader.read()
    assert len(data) == 96
    assert t == pytest.approx(10.0 - 96 * 10 / 9600)  # 96 bytes take 0.1 s at 9600 8N1
    port.close()


def test_port_that_goes_away_raises_port_error(pty_pair) -> None:
    master, path = pty_pair
    port = open_serial(path, 115200)
    reader = TimedReader(port)
    os.close(master)
    with pytest.raises(PortError):
        for _ in range(3):
            reader.read()


def test_loop_url_and_decoder() -> None:
    port = open_serial("loop://", 115200)
    port.write(packet("SR") + packet("PK"))
    data, stamps = _read_until(TimedReader(port), 14)
    frames = Decoder(115200).feed(data, stamps[0])
    assert [f.kind for f in frames] == ["SR", "PK"]
    assert frames[1].t == pytest.approx(stamps[0] + 7 * 10 / 115200)


def test_socket_url_on_loopback() -> None:
    srv = socket.create_server(("127.0.0.1", 0))
    host, portno = srv.getsockname()

    opened = threading.Event()

    def serve() -> None:
        conn, _ = srv.accept()
        opened.wait(2.0)  # pyserial's socket:// open empties its input: bytes sent before are gone
        conn.sendall(packet("PK"))
        time.sleep(0.2)
        conn.close()

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    port = open_serial(f"socket://{host}:{portno}", 115200)
    opened.set()
    data, _ = _read_until(TimedReader(port), 7)
    assert data == packet("PK")
    port.close()
    th.join()
    srv.close()


@pytest.mark.parametrize("url", ["/dev/does-not-exist", "socket://127.0.0.1:1", "nosuch://x"])
def test_bad_serial_url_is_a_port_error(url: str) -> None:
    with pytest.raises(PortError, match="cannot open"):
        open_serial(url, 9600)


def test_virtual_can_bus_round_trip() -> None:
    a, b = open_can("virtual:navhil-test"), open_can("virtual:navhil-test")
    try:
        a.send(can.Message(arbitration_id=0x18F02A80, data=bytes(8), is_extended_id=True))
        msg = b.recv(1.0)
        assert msg is not None and msg.arbitration_id == 0x18F02A80
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize(("spec", "match"), [
    ("udp_multicast:224.0.0.1", "not allowed"), ("virtual", "bad CAN bus spec"),
    ("virtual:x@fast", "bad CAN bitrate"), ("nosuchbus:x", "cannot open CAN bus")])
def test_bad_can_spec(spec: str, match: str) -> None:
    with pytest.raises(PortError, match=match):
        open_can(spec)


def test_a_late_read_is_never_stamped_before_the_previous_reads_bytes_were_through() -> None:
    import serial

    from drivers.ports import TimedReader

    port = serial.serial_for_url("loop://", baudrate=9600, timeout=0.2)
    clock = iter([0.0, 1.0, 1.0015]).__next__  # start; first read at 1.0 s; second 1.5 ms later
    reader = TimedReader(port, 9600, clock=clock)
    port.write(b"x" * 10)
    data, t1 = reader.read()
    assert data == b"x" * 10 and t1 == pytest.approx(1.0 - 10 * 10 / 9600)
    port.write(b"y" * 20)  # 20 bytes "arrived" within 1.5 ms: read minus line time would be 0.98 s
    data, t2 = reader.read()
    assert data == b"y" * 20 and t2 == pytest.approx(1.0)  # not before the first read's bytes were through


def test_socket_bytes_faster_than_the_baud_keep_their_span_and_contradict_it() -> None:
    """``socket://`` delivers as fast as the peer sends: 7-byte packets every 10 ms for 1.5 s (700 B/s)
    at a port told 600 baud (60 B/s). Stamps stay within their reads and span the 1.5 s, and the
    arrivals are found to contradict the baud."""
    from drivers.ports import LineRateCheck

    srv = socket.create_server(("127.0.0.1", 0))
    host, portno = srv.getsockname()
    opened = threading.Event()
    sent: list[float] = []

    def serve() -> None:
        conn, _ = srv.accept()
        opened.wait(2.0)
        start = time.monotonic() + 0.1
        for k in range(150):
            time.sleep(max(0.0, start + 0.01 * k - time.monotonic()))
            sent.append(time.monotonic())
            conn.sendall(packet("PK"))
        time.sleep(0.3)
        conn.close()

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    port = open_serial(f"socket://{host}:{portno}", 600)
    reader = TimedReader(port, 600)
    check = LineRateCheck(reader)
    opened.set()
    reads, overruns = [], []
    deadline = time.monotonic() + 10.0
    while sum(len(d) for d, _, _ in reads) < 150 * 7 and time.monotonic() < deadline:
        data, t, t_read = reader.receive()
        if data:
            reads.append((data, t, t_read))
            if (over := check.check(t_read)) is not None:
                overruns.append(over)
    port.close()
    th.join()
    srv.close()
    assert b"".join(d for d, _, _ in reads) == packet("PK") * 150
    assert all(t <= t_read for _, t, t_read in reads)
    stamps = [t for _, t, _ in reads]
    assert stamps == sorted(stamps)
    # 1050 bytes at 600 baud are 17.5 s of line: the stamps stay on the sender's 1.5 s
    assert stamps[-1] - stamps[0] == pytest.approx(sent[-1] - sent[0], abs=0.5)
    assert overruns and all(o.baud == 600 and o.n_bytes > 1.5 * o.capacity for o in overruns)


def test_slcan_on_a_pty_is_ready_at_once(tmp_path: Path) -> None:
    """python-can waits 2 s after opening an slcan port (for adapters that reset when opened); a pty end
    (a bench's, a simulated rig's) needs no such wait, and the frames of those 2 s would be lost. The
    bound is the wait itself, not a speed: opening a pty takes milliseconds."""
    master, slave = os.openpty()
    link = tmp_path / "can"
    link.symlink_to(os.ttyname(slave))
    t0 = time.monotonic()
    bus = open_can(f"slcan:{link}@500000")
    opened = time.monotonic() - t0
    try:
        bus.send(can.Message(arbitration_id=0x18F02A80, data=bytes(range(8)), is_extended_id=True))
        got = b""
        deadline = time.monotonic() + 5.0
        while b"T18F02A80" not in got and time.monotonic() < deadline:
            r, _, _ = select.select([master], [], [], 0.2)
            if r:
                got += os.read(master, 1024)
        assert b"T18F02A8080001020304050607\r" in got
        assert opened < 1.5
    finally:
        bus.shutdown()
        os.close(master)
        os.close(slave)
