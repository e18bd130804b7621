"""The slcan adapter hub: python-can's slcan bus at each pty end, frames relayed both ways between
processes, adapter commands answered as an adapter does; SocketCAN vcan where the kernel has it."""

from __future__ import annotations

import multiprocessing as mp
import os
import time

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import ports
from drivers.frames import ImuFrame
from drivers.j1939 import imu_messages
from hil.canlink import ERROR, OK, SlcanHub, _Channel, frame_bits, has_socketcan, reply, vcan_kwargs
from hil.replay import open_bus


def _same(a: can.Message, b: can.Message) -> bool:
    return a.equals(b, timestamp_delta=None, check_channel=False, check_direction=False)


def _traffic() -> list[can.Message]:
    out = []
    for k in range(20):
        out += imu_messages(ImuFrame("imu440", "S1", None, (0.1 * k, -0.2, 9.8), (0.01 * k, 0.0, -0.03)))
    out += [can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b""),
            can.Message(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True, dlc=4),
            can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, is_remote_frame=True, dlc=0),
            can.Message(arbitration_id=0x321, is_extended_id=False, is_fd=True, data=bytes(range(12)))]
    return out


def _echo(kwargs: dict, n: int, conn: mp.connection.Connection) -> None:
    """Another process: receive ``n`` frames on one end and send each back."""
    bus = open_bus(kwargs)
    try:
        conn.send("ready")
        for _ in range(n):
            msg = bus.recv(5.0)
            if msg is None:
                break
            bus.send(msg)
    finally:
        bus.shutdown()


def test_round_trip_both_directions_between_processes() -> None:
    sent = _traffic()
    ctx = mp.get_context("fork")
    with SlcanHub(3) as hub:
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_echo, args=(hub.bus_kwargs(1), len(sent), child), daemon=True)
        proc.start()
        assert parent.poll(10)
        bus = hub.bus(0)
        listener = open_bus({**hub.bus_kwargs(2), "listen_only": True})
        try:
            back, heard = [], []
            for m in sent:
                bus.send(m)
                back.append(bus.recv(2.0))
            heard = [listener.recv(2.0) for _ in range(2 * len(sent))]
            listener.send(sent[0])  # listen-only: the adapter refuses it, nobody hears it
            assert bus.recv(0.2) is None
        finally:
            bus.shutdown()
            listener.shutdown()
            proc.join(5)
    assert all(b is not None and _same(b, m) for b, m in zip(back, sent, strict=True))
    # the third end heard each frame twice: once out, once back
    assert all(h is not None and _same(h, sent[k // 2]) for k, h in enumerate(heard))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.booleans(), st.integers(0, 0x1FFFFFFF), st.binary(max_size=8)), min_size=1,
                max_size=5))
def test_any_classic_frame_crosses_unchanged(frames: list[tuple[bool, int, bytes]]) -> None:
    msgs = [can.Message(arbitration_id=i if ext else i & 0x7FF, is_extended_id=ext, data=d)
            for ext, i, d in frames]
    with SlcanHub(2) as hub:
        a, b = hub.bus(0), hub.bus(1)
        try:
            for m in msgs:
                a.send(m)
            got = [b.recv(2.0) for _ in msgs]
        finally:
            a.shutdown()
            b.shutdown()
    assert all(g is not None and _same(g, m) for g, m in zip(got, msgs, strict=True))


def test_frames_take_the_bus_for_their_bit_time() -> None:
    burst = imu_messages(ImuFrame("imu440", "S1", None, (0.1, -0.2, 9.8), (0.01, 0.0, -0.03))) * 5
    bits = 67 + 64  # a 29-bit id and 8 data bytes, without stuff bits
    with SlcanHub(2) as hub:
        a, b = hub.bus(0, bitrate=10_000), hub.bus(1, bitrate=10_000)
        try:
            t0 = time.monotonic()
            for m in burst:
                a.send(m)
            arrivals = []
            for _ in burst:
                assert b.recv(2.0) is not None
                arrivals.append(time.monotonic() - t0)
        finally:
            a.shutdown()
            b.shutdown()
    frame_time = bits / 10_000  # 13.1 ms
    assert arrivals[0] >= frame_time * 0.9
    assert 0.9 * len(burst) * frame_time < arrivals[-1] < 2 * len(burst) * frame_time  # wide: a busy machine


@pytest.mark.parametrize(("line", "bits"), [(b"t1232AABB", 63), (b"T18F02A808" + b"00" * 8, 131),
                                            (b"r1230", 47), (b"R18F02A800", 67)])
def test_frame_bits(line: bytes, bits: int) -> None:
    assert frame_bits(line) == bits


def test_version_and_serial_number_as_python_can_reads_them() -> None:
    with SlcanHub(2) as hub:
        bus = hub.bus(0)
        try:
            assert bus.get_version(2.0) == (10, 13)
            assert bus.get_serial_number(2.0) == "A1B2"
        finally:
            bus.shutdown()


@pytest.mark.parametrize(("state", "line", "answer", "relayed"), [
    ("closed", b"O", OK, False),
    ("open", b"O", ERROR, False),  # already open
    ("closed", b"L", OK, False),
    ("open", b"C", OK, False),
    ("closed", b"S6", OK, False),
    ("open", b"S6", ERROR, False),  # bit rate only while closed
    ("closed", b"S9", ERROR, False),
    ("closed", b"s031C", OK, False),
    ("closed", b"F", ERROR, False),
    ("open", b"F", b"F00\r", False),
    ("closed", b"V", b"V1013\r", False),
    ("open", b"t1232AABB", b"z\r", True),
    ("open", b"T18F02A808" + b"00" * 8, b"Z\r", True),
    ("open", b"r1230", b"z\r", True),
    ("closed", b"t1232AABB", ERROR, False),  # channel not open
    ("listen", b"t1232AABB", ERROR, False),
    ("open", b"t1233AABB", ERROR, False),  # length code says 3 bytes, 2 came
    ("open", b"t8002AABB", ERROR, False),  # 11-bit id above 0x7FF
    ("open", b"t1239" + b"00" * 9, ERROR, False),  # classic CAN carries at most 8
    ("open", b"d1239" + b"00" * 12, b"z\r", True),  # FD: code 9 is 12 bytes
    ("open", b"Q", ERROR, False),
])
def test_adapter_answers(state: str, line: bytes, answer: bytes, relayed: bool) -> None:
    ch = _Channel(-1, mode=state)
    got, frame = reply(ch, line)
    assert got == answer
    assert (frame == line) if relayed else frame is None


def test_a_host_that_stops_reading_does_not_stall_the_bus() -> None:
    frame = can.Message(arbitration_id=0x18F02A80, data=bytes(8))
    with SlcanHub(3) as hub:
        a, b = hub.bus(0, bitrate=1_000_000), hub.bus(1, bitrate=1_000_000)
        idle = ports.open_serial(hub.paths[2], 115200, timeout=2.0)  # a host speaking slcan by hand
        try:
            idle.write(b"O\rV\r")
            assert idle.read_until(b"V1013\r").endswith(b"V1013\r")  # its channel is open
            for _ in range(1500):  # about 40 kB for the idle host: more than its pty holds
                a.send(frame)
                assert b.recv(2.0) is not None
            idle.reset_input_buffer()
            idle.write(b"F\r")
            assert idle.read_until(b"F08\r").endswith(b"F08\r")  # status: data overrun
        finally:
            a.shutdown()
            b.shutdown()
            idle.close()


def test_a_host_that_only_sends_and_never_reads_its_answers_keeps_the_bus_going() -> None:
    """python-can's slcan bus reads its port only in ``recv``: a unit that only sends (a gateway's CAN
    output) leaves every acknowledgement unread. Its pty fills after some kB; the hub must drop the
    answers then (as an adapter's full buffer does), not block on them and stop the bus."""
    with SlcanHub(2) as hub:
        sender = ports.open_serial(hub.paths[0], 115200, timeout=2.0)  # a host that never reads
        sender.write_timeout = 10.0  # a hub that stops reading it fails the test instead of hanging it
        listener = ports.open_serial(hub.paths[1], 115200, timeout=0.5)  # counts the frames it gets
        try:
            listener.write(b"S8\rO\rV\r")
            assert listener.read_until(b"V1013\r").endswith(b"V1013\r")
            sender.write(b"S8\rO\r")
            n = 12000  # 2 bytes of acknowledgement each: 24 kB unread, more than the pty holds
            line = b"T18F02A808" + bytes(range(8)).hex().upper().encode() + b"\r"
            got = bytearray()
            deadline = time.monotonic() + 60.0
            for k in range(1, n // 50 + 1):
                sender.write(line * 50)
                # the listener takes each batch before the next: a listener slowed by a busy machine
                # would otherwise have frames dropped for it, as the hub drops them for a host not reading
                while got.count(b"T18F02A80") < 50 * k and time.monotonic() < deadline:
                    got += listener.read(max(listener.in_waiting, 1))
            assert got.count(b"T18F02A80") == n
        finally:
            listener.close()
            sender.close()


def test_open_and_close_change_the_channel() -> None:
    ch = _Channel(-1)
    reply(ch, b"O")
    assert ch.mode == "open"
    reply(ch, b"C")
    assert ch.mode == "closed"
    reply(ch, b"Z1")
    assert ch.timestamps
    reply(ch, b"S4")
    assert ch.bitrate == 125_000


def test_hub_needs_two_ends() -> None:
    with pytest.raises(ValueError, match="two"):
        SlcanHub(1)


WHY_NOT = has_socketcan()[1]
NO_VCAN = WHY_NOT or ("" if os.path.exists("/sys/class/net/vcan0") else
                      "no vcan0 (ip link add dev vcan0 type vcan; ip link set up vcan0)")


@pytest.mark.skipif(bool(NO_VCAN), reason=NO_VCAN)
def test_socketcan_vcan_round_trip() -> None:
    a, b = can.Bus(**vcan_kwargs()), can.Bus(**vcan_kwargs())
    try:
        for m in _traffic()[:10]:
            a.send(m)
            got = b.recv(1.0)
            assert got is not None and _same(got, m)
    finally:
        a.shutdown()
        b.shutdown()



def _frames_through_the_end(kind: str, steps: list[tuple[bytes, bytes]]) -> list[bytes]:
    """A host speaking slcan by hand to the hub (``kind`` "hub": frames read at its other end) or to the
    bench's out-can end (``kind`` "bench": frames as it took them): each step's bytes written, its
    answer awaited; the frames that crossed, as slcan lines."""
    from tools.bench.outputs import OutCan

    hub = SlcanHub(2) if kind == "hub" else None
    end = OutCan() if hub is None else None
    if end is not None:
        end.start()
    path = end.path if end is not None else hub.paths[0]
    host = ports.open_serial(path, 115200, timeout=5.0)
    other = ports.open_serial(hub.paths[1], 115200, timeout=2.0) if hub is not None else None
    try:
        if other is not None:
            other.write(b"S6\rO\r")
            assert other.read(2) == OK + OK
        for data, answer in steps:
            for k in range(0, len(data), 7):  # lines reach the end in pieces, as a serial line gives them
                host.write(data[k:k + 7])
                time.sleep(0.002)
            assert host.read(len(answer)) == answer, data
        if other is not None:
            got = other.read_until(OK)
            return [got[:-1]] if got.endswith(OK) else []
        deadline = time.monotonic() + 5.0
        while end is not None and not end.got and time.monotonic() < deadline:
            time.sleep(0.01)
        return [b"T%08X%d%s" % (m.arbitration_id, m.dlc, bytes(m.data).hex().upper().encode())
                for _, m in end.got] if end is not None else []
    finally:
        host.close()
        if other is not None:
            other.close()
        if hub is not None:
            hub.close()
        if end is not None:
            end.close()


@pytest.mark.parametrize("kind", ["hub", "bench"])
def test_the_hub_and_the_benchs_output_end_take_lines_alike(kind: str) -> None:
    """One step takes a host's bytes at both: lines cut into pieces are joined at their CR and answered,
    a line longer than slcan allows (garbage without a CR) is dropped with BEL, a frame crosses once."""
    from hil.canlink import MAX_LINE

    line = b"T18F02A808" + bytes(range(8)).hex().upper().encode()
    steps = [(b"x" * (MAX_LINE + 1), ERROR), (b"S6\r", OK), (b"O\r", OK), (b"V\r", b"V1013" + OK),
             (line + b"\r", b"Z" + OK)]
    assert _frames_through_the_end(kind, steps) == [line]
