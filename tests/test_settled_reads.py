"""Settled reads (``drivers.ports.TimedReader(settle=True)``, what the logger reads with when it has no
CAN output): after a read's first byte the reader waits for the rest of the message, and takes the
bytes that came meanwhile into the same read only when they went on without a pause, so every byte
keeps the time it would have had in reads of its own. The clock is the test's, so the bytes "arrive"
exactly when the test says; the port is a real pyserial loop."""

from __future__ import annotations

import itertools
import os
import time
import tty

import pytest
import serial

from drivers import ports
from drivers.ports import SETTLE_MAX, TimedReader

BAUD = 9600
BYTE = 10 / BAUD  # s a byte takes on the line (8N1)


def _reader(times: list[float], during_wait: bytes) -> tuple[TimedReader, serial.SerialBase, list[float]]:
    """A settled reader on ``loop://`` whose clock gives ``times`` in turn and whose wait writes
    ``during_wait`` into the port (the bytes that come while it waits); the waits asked for are listed."""
    port = serial.serial_for_url("loop://", baudrate=BAUD, timeout=0.2)
    waits: list[float] = []

    def sleep(s: float) -> None:
        waits.append(s)
        if during_wait:
            port.write(during_wait)

    return TimedReader(port, BAUD, clock=iter(times).__next__, settle=True, sleep=sleep), port, waits


def test_bytes_that_continue_the_read_join_it_with_the_times_they_would_have_had() -> None:
    # start at 0; 10 bytes in at 1.0 s; 8 more come on behind them during the wait, read at once
    reader, port, waits = _reader([0.0, 1.0, 1.0 + 8 * BYTE], b"b" * 8)
    port.write(b"a" * 10)
    data, t, t_read = reader.receive()
    assert data == b"a" * 10 + b"b" * 8
    assert t == pytest.approx(1.0 - 10 * BYTE)  # the first byte: read time minus line time
    assert t_read == pytest.approx(1.0 + 8 * BYTE)
    # the wait ends the settle time after the first byte: 40 bytes at 9600 baud is more than its cap
    assert waits == [pytest.approx(t + SETTLE_MAX - 1.0)]
    assert t + len(data) * BYTE <= t_read + 1e-12  # spread on from the first byte, none after the read


def test_bytes_after_a_pause_are_a_read_of_their_own() -> None:
    # the 8 later bytes are read 50 ms on: on the line they would have ended 42 ms before, a pause
    # (or a thread that woke late): spread on from the first read they would be stamped too early
    reader, port, _ = _reader([0.0, 1.0, 1.05], b"b" * 8)
    port.write(b"a" * 10)
    first = reader.receive()
    assert first == (b"a" * 10, pytest.approx(1.0 - 10 * BYTE), 1.0)
    second = reader.receive()  # from what the wait found: the clock is not asked again
    assert second == (b"b" * 8, pytest.approx(1.05 - 8 * BYTE), 1.05)
    assert reader.bytes_read == 18


def test_a_wait_that_finds_nothing_more_finds_the_port_empty() -> None:
    reader, port, _ = _reader([0.0, 1.0, 1.02], b"")
    port.write(b"a")
    data, t, t_read = reader.receive()
    assert (data, t, t_read) == (b"a", pytest.approx(1.0 - BYTE), 1.02)
    assert reader.last_empty == 1.02  # no later read can begin before it


def test_settled_reads_on_a_pty_keep_every_byte_in_order_and_stamps_in_their_bounds() -> None:
    """A real pty and the real clock: a message written a few bytes at a time over its line time at
    4800 baud comes in fewer reads than a reader per byte would make, every byte once, in order, each
    read stamped no later than it returned and no earlier than the previous read's bytes' end."""
    master, slave = os.openpty()
    try:
        tty.setraw(master)
        tty.setraw(slave)
        port = ports.open_serial(os.ttyname(slave), 4800)
        reader = TimedReader(port, 4800, settle=True)
        message = bytes(range(48, 48 + 60))
        for i in range(0, len(message), 3):
            os.write(master, message[i:i + 3])
            time.sleep(3 * 10 / 4800)  # the line's pace
        got, reads = b"", []
        deadline = time.monotonic() + 10.0
        while len(got) < len(message) and time.monotonic() < deadline:
            data, t, t_read = reader.receive()
            if data:
                got += data
                reads.append((t, t_read, len(data)))
        assert got == message
        assert len(reads) < len(message) // 3  # not one read per write: the reads settled
        for (t0, r0, n0), (t1, r1, _) in itertools.pairwise(reads):
            assert t0 <= r0 and t1 <= r1
            assert t1 >= min(t0 + n0 * 10 / 4800, r0) - 1e-12
        port.close()
    finally:
        for fd in (master, slave):
            try:
                os.close(fd)
            except OSError:
                pass
