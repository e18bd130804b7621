"""One thread reads every set-up serial port (``tools.logger.port_readers.PortHub``): each port's reads
come out as its own reader thread would give them (bytes exact, stamps in order and never later than
the read), a port that goes away goes back to its reader, which reopens it and gives it to the hub
again, and a stop hands every port back so that each reader ends. Real ptys and paced writers."""

from __future__ import annotations

import queue
import threading
import time

from drivers import registry
from hil.vserial import start_paced_writer
from tests.test_logger import Port, stream
from tools.logger.port_readers import Item, Kind, PortHub, SerialReader

TIMEOUT = 30.0  # s: only against a hang


def items(q: queue.SimpleQueue) -> list[Item]:
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out


def wait_until(what, timeout: float = TIMEOUT) -> None:
    deadline = time.monotonic() + timeout
    while not what():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def start(ports: dict[str, Port], settle: dict[str, bool]) -> tuple[PortHub, list[SerialReader],
                                                                    queue.SimpleQueue, threading.Event]:
    q: queue.SimpleQueue = queue.SimpleQueue()
    stop = threading.Event()
    hub = PortHub(stop)
    readers = [SerialReader(name, str(p.link), registry.get(name).baud, 10.0, q, stop, setup=False,
                            settle=settle[name], hub=hub) for name, p in ports.items()]
    hub.start()
    for r in readers:
        r.start()
    return hub, readers, q, stop


def finish(hub: PortHub, readers: list[SerialReader], stop: threading.Event) -> None:
    stop.set()
    hub.wake()
    for r in readers:
        r.join(TIMEOUT)
    hub.join(TIMEOUT)


def test_one_hub_thread_reads_every_port_bit_exact_with_stamps_in_order(tmp_path):
    ports = {name: Port(tmp_path / name) for name in ("imu440", "superstar2", "kvh")}
    settle = {"imu440": True, "superstar2": False, "kvh": True}
    streams = {name: stream(name, 1.0, 4.0) for name in ports}
    hub, readers, q, stop = start(ports, settle)
    try:
        wait_until(lambda: hub.reading == set(ports))  # no setup: each port goes to the hub at once
        t0 = time.monotonic() + 0.2
        writers = [start_paced_writer(ports[n].pty.master, times, chunks, registry.get(n).baud, t0)
                   for n, (times, chunks) in streams.items()]
        for w in writers:
            w.join(TIMEOUT)
        time.sleep(0.5)
        assert hub.reading == set(ports) and hub.is_alive()
    finally:
        finish(hub, readers, stop)
        for p in ports.values():
            p.close()
    got = items(q)
    assert not hub.is_alive() and not any(r.is_alive() for r in readers)
    for name, (_, chunks) in streams.items():
        raw = [(i.t, *i.payload) for i in got if i.kind is Kind.RAW and i.device == name]  # t, data, t_read
        assert b"".join(d for _, d, _ in raw) == b"".join(chunks), name
        stamps = [t for t, _, _ in raw]
        assert stamps == sorted(stamps), name
        assert all(t <= t_read for t, _, t_read in raw), name
        # the reads decode to every frame: none lost, none made up
        dec = registry.get(name).decoder(registry.get(name).baud)
        frames = [f for t, d, t_read in raw for f in dec.feed(d, t, t_read)]
        sent = registry.get(name).decoder(registry.get(name).baud)
        assert len(frames) == len([f for c in chunks for f in sent.feed(c)]) > 0, name
        assert dec.stats.bytes_discarded == 0, name
    stopped = [i.device for i in got if i.kind is Kind.STOPPED]
    assert sorted(stopped) == sorted(ports)


def test_a_port_lost_under_the_hub_is_reopened_by_its_reader_and_read_by_the_hub_again(tmp_path):
    imu = Port(tmp_path / "imu440")
    first, second = stream("imu440", 1.0, 2.0), stream("imu440", 3.0, 4.0)
    hub, readers, q, stop = start({"imu440": imu}, {"imu440": True})
    seen: list[Item] = []

    def saw(kind: Kind) -> bool:
        seen.extend(items(q))
        return any(i.kind is kind for i in seen)

    try:
        wait_until(lambda: hub.reading == {"imu440"})
        writer = start_paced_writer(imu.pty.master, *first, 115200, time.monotonic() + 0.1)
        writer.join(TIMEOUT)
        time.sleep(0.3)
        imu.pty.close()  # unplugged (the link stays, as a device name does)
        wait_until(lambda: saw(Kind.LOST))
        assert hub.reading == frozenset() and readers[0].is_alive()
        imu.replace()  # plugged in again at the same name
        wait_until(lambda: saw(Kind.BACK))
        wait_until(lambda: hub.reading == {"imu440"})
        writer = start_paced_writer(imu.pty.master, *second, 115200, time.monotonic() + 0.1)
        writer.join(TIMEOUT)
        time.sleep(0.3)
    finally:
        finish(hub, readers, stop)
        imu.close()
    seen.extend(items(q))
    kinds = [i.kind for i in seen if i.kind is not Kind.PORT]
    lost, back = kinds.index(Kind.LOST), kinds.index(Kind.BACK)
    assert lost < back and kinds[-1] is Kind.STOPPED
    raw = [i.payload[0] for i in seen if i.kind is Kind.RAW]
    assert b"".join(raw) == b"".join(first[1]) + b"".join(second[1])
    before = sum(1 for k in kinds[:lost] if k is Kind.RAW)
    assert b"".join(raw[:before]) == b"".join(first[1])  # every byte before the loss, before it


def test_a_port_without_a_descriptor_to_wait_on_is_read_by_its_own_thread():
    """``loop://`` has no descriptor to wait on: its reader keeps reading in its own thread."""
    q: queue.SimpleQueue = queue.SimpleQueue()
    stop = threading.Event()
    hub = PortHub(stop)
    reader = SerialReader("imu440", "loop://", 115200, 100.0, q, stop, setup=False, hub=hub)
    hub.start()
    reader.start()
    try:
        packets = b"".join(stream("imu440", 1.0, 1.2)[1])
        reader._port.write(packets)
        deadline = time.monotonic() + TIMEOUT
        got = b""
        while len(got) < len(packets) and time.monotonic() < deadline:
            got += b"".join(i.payload[0] for i in items(q) if i.kind is Kind.RAW)
            time.sleep(0.02)
        assert got == packets and hub.reading == frozenset()
    finally:
        finish(hub, [reader], stop)
    assert not reader.is_alive() and not hub.is_alive()
