"""USB-serial latency: the logger asks each port for low-latency delivery (a pty refuses: recorded as not
supported), measures how coarsely each port hands its bytes over, records it in the closing ``log``
record, and warns once (stderr and /diagnostics) when first-byte stamps are coarser than 1 ms. A port
that holds bytes back is played by a writer that hands them over every 16 ms, as an FTDI adapter's
default latency timer does."""

from __future__ import annotations

import multiprocessing as mp
import os
import time

from drivers import ports as drv_ports
from drivers.ports import DeliveryGranularity
from hil.vserial import PtyPair, wait_until
from tests.test_logger import (
    ALL_PORTS,
    BAUD,
    Port,
    log_metadata,
    start_logger,
    stop_logger,
    stream,
    wait_drained,
    write_streams,
)
from tools.capture.reader import Capture

TIMER = 0.016  # s: an FTDI adapter's default latency timer
COARSE_WORDS = "first-byte stamps are that coarse"


def _held_back(fd: int, others: list[int], times: list[float], chunks: list[bytes], t0: float) -> None:
    """Every TIMER s, everything that came due since the last tick, in one write."""
    for other in others:
        os.close(other)
    data = [(t0 + t, c) for t, c in zip(times, chunks, strict=True)]
    k, tick = 0, t0
    while k < len(data):
        tick += TIMER
        wait_until(tick)
        out = b""
        while k < len(data) and data[k][0] <= tick:
            out += data[k][1]
            k += 1
        if out:
            os.write(fd, out)


def test_a_port_that_holds_bytes_back_is_warned_about_once_and_measured(tmp_path):
    port = Port(tmp_path / "imu440")
    try:
        out = tmp_path / "drive.mcap"
        times, chunks = stream("imu440", 0.0, 6.0)
        proc = start_logger({"imu440": port}, out, "--method", "none", "--no-setup")
        others = [f for p in ALL_PORTS for f in (p.pty.master, p.pty.slave) if f != port.pty.master]
        args = (port.pty.master, others, times, chunks, time.monotonic() + 0.1)
        w = mp.get_context("fork").Process(target=_held_back, daemon=True, args=args)
        w.start()
        w.join(30)
        wait_drained(port)
        rc, err = stop_logger(proc)
    finally:
        port.close()
    assert rc == 0, err
    assert err.count(COARSE_WORDS) == 1, err
    delivery = log_metadata(out)["ports"]["imu440"]
    assert delivery["low_latency"].startswith("not supported")  # a pty: ENOTTY
    assert delivery["granularity_ms"] > 5.0  # 16 ms less a read's line time
    assert delivery["reads"] > 100
    with Capture(out) as c:
        said = [(t, m.message) for t, m in c.decoded("/diagnostics") if COARSE_WORDS in m.message]
        last_read = max(t for t, _ in c.raw("imu440"))
    assert len(said) == 1 and said[0][1].startswith("imu440:")
    assert said[0][0] < last_read - 1.0  # told while recording, once 100 reads could judge it


def test_ports_that_deliver_as_bytes_come_are_measured_fine_and_not_warned_about(tmp_path):
    made = {name: Port(tmp_path / name) for name in BAUD}
    try:
        out = tmp_path / "drive.mcap"
        streams = {name: stream(name, 0.0, 5.0) for name in BAUD}
        proc = start_logger(made, out, "--method", "none", "--no-setup")
        _, writers = write_streams(made, streams)
        for w in writers:
            w.join(30)
        for p in made.values():
            wait_drained(p)
        rc, err = stop_logger(proc)
    finally:
        for p in made.values():
            p.close()
    assert rc == 0, err
    assert COARSE_WORDS not in err
    delivery = log_metadata(out)["ports"]
    assert set(delivery) == set(BAUD)
    for name in ("imu440", "kvh"):  # enough reads to judge in 5 s
        assert delivery[name]["granularity_ms"] < 1.0, delivery
    assert all("Inappropriate ioctl" in d["low_latency"] for d in delivery.values())


def test_low_latency_on_a_pty_is_not_supported_and_no_error():
    pair = PtyPair()
    try:
        port = drv_ports.open_serial(pair.path, 115200)
        try:
            assert drv_ports.set_low_latency(port).startswith("not supported")
        finally:
            port.close()
        loop = drv_ports.open_serial("loop://", 115200)
        assert drv_ports.set_low_latency(loop) == "not supported: not a local serial port"
    finally:
        pair.close()


def test_delivery_granularity_from_reads():
    byte_time = 10.0 / 115200
    fine = DeliveryGranularity(byte_time)  # 3 bytes every 3 byte times: as they come
    for k in range(300):
        fine.add(k * 3 * byte_time, 3)
    assert fine.value is not None and fine.value < 1e-6
    held = DeliveryGranularity(byte_time)  # 50 bytes every 16 ms
    assert held.value is None
    for k in range(300):
        held.add(k * TIMER, 50)
    assert abs(held.value - (TIMER - 50 * byte_time)) < 1e-9
