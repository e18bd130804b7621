"""The live view of streams that are not recorded (``tools.logger.live_feed``), as users reach it: a real
``navhil simulate --live --view`` and a real ``navhil replay --live`` subprocess, a real Foxglove WebSocket
client (``tests/live_client.py``) subscribing and decoding with the schemas the server advertised. The
view's channels carry a capture's schemas (the very bytes a capture holds), and what it serves is what
was sent: every IMU packet in order, a replay's packets equal to the capture's."""

from __future__ import annotations

import base64
import dataclasses
import itertools
import math
import os
import re
import select
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from firmware_sim.streams import drive
from hil.vserial import PtyPair
from tests.live_client import Client, interrupt
from tests.test_live_view import NAVHIL, ROOT, SCENARIO, START, TIMEOUT, free_port
from tools.capture.reader import Capture
from tools.capture.simulated import write_capture

SERVED = ["/imu", "/gps/fix", "/compass/heading", "/status"]


class Command:
    """A navhil subprocess whose output (stdout and stderr together) is read by a thread, so that it
    never blocks on a full pipe; ``url_port`` waits for the live view's address in it."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([*NAVHIL, *args], cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def url_port(self) -> int:
        deadline = time.monotonic() + TIMEOUT
        while (m := re.search(r"live view on ws://127\.0\.0\.1:(\d+)", self.output)) is None:
            assert self.proc.poll() is None, self.output
            assert time.monotonic() < deadline, f"no live view in {TIMEOUT} s: {self.output}"
            time.sleep(0.05)
        return int(m.group(1))

    def stop(self) -> int:
        try:
            return interrupt(self.proc, TIMEOUT)
        finally:
            self._reader.join(TIMEOUT)


def capture_schemas(path: Path) -> dict[str, tuple[str, str, bytes]]:
    """topic -> (schema name, encoding, data) as the capture holds them."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return {ch.topic: (summary.schemas[ch.schema_id].name, summary.schemas[ch.schema_id].encoding,
                       summary.schemas[ch.schema_id].data)
            for ch in summary.channels.values() if ch.schema_id}


def receive(client: Client, topics: list[str], enough: dict[str, int]) -> dict[str, list]:
    """Subscribe to ``topics`` and take (log time ns, arrival ns, decoded message) until each topic of
    ``enough`` has that many (or TIMEOUT)."""
    client.subscribe(topics)
    got: dict[str, list] = {t: [] for t in topics}
    deadline = time.monotonic() + TIMEOUT
    while any(len(got[t]) < n for t, n in enough.items()) and time.monotonic() < deadline:
        m = client.recv(1.0)
        if m is not None:
            got[m.topic].append((m.log_time_ns, m.t_recv_ns, client.decoder(m.topic)(m.data)))
    return got


def check_served_like_a_capture(client: Client, capture: Path) -> None:
    """The view offers the decoded topics and /status, no raw channel, each decoded topic with the
    schema a capture holds for it, byte for byte."""
    client.wait_for_topics(SERVED, TIMEOUT)
    assert not any(t.endswith("/raw") for t in client.channels)
    schemas = capture_schemas(capture)
    for topic in ("/imu", "/gps/fix", "/compass/heading"):
        ch = client.channels[topic]
        name, encoding, data = schemas[topic]
        assert (ch["schemaName"], ch["encoding"]) == (name, encoding)
        assert base64.b64decode(ch["schema"]) == data


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    """The test scenario as a capture, without its CAN bus (the replay then plays the serial devices
    only; the view's schemas are compared with this capture's)."""
    d = drive(SCENARIO, seed=3, duration=START + 40)
    return write_capture(dataclasses.replace(d, bus=[]), tmp_path_factory.mktemp("feed") / "drive.mcap")


# --- navhil simulate --live --view ---------------------------------------------------------------
@pytest.mark.slow
def test_simulate_view_serves_the_rigs_streams_decoded(capture):
    """``navhil simulate suburban --live --can --view``: the client is offered /imu, /gps/fix,
    /compass/heading and /status with a capture's schemas, decodes every IMU packet in order (the
    devices' processes tell the view each write: none is missing), sane values (gravity, a fix on the
    drive), log times of now, and a /status with every device streaming, the bus too."""
    sim = Command("simulate", "suburban", "--live", "--can", "--start", "60", "--view", "127.0.0.1:0")
    try:
        with Client(sim.url_port()) as client:
            check_served_like_a_capture(client, capture)
            got = receive(client, SERVED, {"/imu": 300, "/gps/fix": 2, "/compass/heading": 20, "/status": 3})
    finally:
        rc = sim.stop()
    assert rc == 0, sim.output
    assert "simulate: stopped" in sim.output
    imu = [m for _, _, m in got["/imu"]]
    assert len(imu) >= 300
    assert all(8.0 < math.dist((0, 0, 0), (m.accel.x, m.accel.y, m.accel.z)) < 12.0 for m in imu)
    seqs = [m.seq for m in imu]
    assert all(b == (a + 1) % 65536 for a, b in itertools.pairwise(seqs)), seqs
    for t_log, t_recv, _ in got["/imu"]:
        assert 0 <= t_recv - t_log < TIMEOUT * 1e9  # stamped when sent, on the POSIX clock
    assert len(got["/gps/fix"]) >= 2 and len(got["/compass/heading"]) >= 20
    status = got["/status"][-1][2]
    assert "file" not in status  # nothing is recorded
    assert set(status["devices"]) == {"imu440", "superstar2", "kvh", "can"}
    assert status["devices"]["imu440"]["state"] == "ok" and status["devices"]["imu440"]["rate_hz"] > 50
    assert status["devices"]["can"]["frames"] > 0
    assert all(d["errors"] == 0 for d in status["devices"].values()), status
    assert status["view"]["clients"] >= 1 and status["view"]["subscriptions"] == 4


def test_a_view_that_stops_reading_never_holds_up_the_devices(tmp_path):
    """The simulated rig told to a consumer that blocks at its first item (a view that stopped): the
    devices' pipes fill and what they say is lost to the view, while the IMU-440 streams on its pty
    without a gap in its packet counter, at 2x so that the pipes fill within seconds."""
    from drivers import registry
    from firmware_sim.rig import LiveSim

    d = drive(SCENARIO, seed=3)
    stuck = threading.Event()
    told = []

    def on_sent(name: str, t: float, item: object) -> None:
        told.append(name)
        stuck.wait()  # blocks the relay's thread until the test ends

    data = b""
    with LiveSim(tmp_path / "ports") as sim:
        fd = os.open(sim.paths["imu440"], os.O_RDONLY | os.O_NOCTTY)
        try:
            sim.run(d, speed=2.0, start=START, on_sent=on_sent)
            deadline = time.monotonic() + 12.0  # 24 s of drive: the IMU pipe's 64 KiB are full after ~7 s
            while time.monotonic() < deadline:
                if select.select([fd], [], [], 0.5)[0]:
                    data += os.read(fd, 1 << 16)
            taken = len(told)
        finally:
            stuck.set()
            os.close(fd)
    assert taken == 1  # the consumer took one item and then nothing, all along
    dec = registry.get("imu440").decoder(115200)
    seqs = [f.seq for f in dec.feed(data) + dec.finish() if hasattr(f, "seq") and f.seq is not None]
    assert len(seqs) > 2000, len(seqs)
    assert all(b == (a + 1) % 65536 for a, b in itertools.pairwise(seqs))


def run_fails(*args: str) -> str:
    r = subprocess.run([*NAVHIL, *args], cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    return r.stderr


def test_simulate_view_refuses_bad_input_in_one_line():
    """--view without --live, --view-allow-remote without --view, a host beyond this machine, a bad
    address and a port in use: one line, exit 2."""
    assert "--view goes with --live" in run_fails("simulate", "suburban", "-o", "x.mcap", "--view")
    assert "needs --view" in run_fails("simulate", "suburban", "--live", "--view-allow-remote")
    assert "--view-allow-remote" in run_fails("simulate", "suburban", "--live", "--view", "0.0.0.0:8765")
    assert "give HOST:PORT" in run_fails("simulate", "suburban", "--live", "--view", "nowhere")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert "cannot serve the view" in run_fails("simulate", "suburban", "--live", "--view",
                                                    f"127.0.0.1:{port}")


# --- navhil replay --live ------------------------------------------------------------------------
class Unit:
    """The far ends of three ptys that a replay plays onto: read and thrown away, as a unit that
    listens."""

    def __init__(self) -> None:
        self.ptys = {flag: PtyPair() for flag in ("--imu", "--gps", "--compass")}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        fds = [p.master for p in self.ptys.values()]
        while not self._stop.is_set():
            for fd in select.select(fds, [], [], 0.1)[0]:
                try:
                    os.read(fd, 1 << 16)
                except OSError:
                    pass

    def args(self) -> list[str]:
        return [a for flag, p in self.ptys.items() for a in (flag, p.path)]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        for p in self.ptys.values():
            p.close()


@pytest.mark.slow
def test_replay_live_serves_the_stimulus_as_it_is_sent(capture):
    """``navhil replay CAPTURE --live``: the client decodes the IMU packets the replay sends, in order
    from the window's start with none missing, each equal to the capture's packet of that counter
    (the replay sends the capture's bytes), fixes and headings beside them, a /status of the devices;
    the replay itself goes on to its end and its report."""
    unit = Unit()
    replay = Command("replay", str(capture), "--from", str(START), "--to", str(START + 20), *unit.args(),
                     "--live", f"127.0.0.1:{free_port()}")
    try:
        with Client(replay.url_port()) as client:
            check_served_like_a_capture(client, capture)
            got = receive(client, SERVED, {"/imu": 500, "/gps/fix": 3, "/compass/heading": 30, "/status": 2})
        rc = replay.proc.wait(TIMEOUT * 2)
    finally:
        replay.stop()
        unit.close()
    assert rc in (0, 1), replay.output  # the verdict is the report's (the unit here sends nothing)
    assert "port        sent" in replay.output
    with Capture(capture) as c:
        recorded = {m.seq: m for _, m in c.decoded("/imu")}
    imu = [m for _, _, m in got["/imu"]]
    assert len(imu) >= 500
    seqs = [m.seq for m in imu]
    assert all(b == a + 1 for a, b in itertools.pairwise(seqs)), seqs
    def values(m):
        return (m.accel.x, m.accel.y, m.accel.z, m.gyro.x, m.gyro.y, m.gyro.z)
    for m in imu:
        assert values(m) == values(recorded[m.seq])
    times = [t for t, _, _ in got["/imu"]]
    assert times == sorted(times)
    assert len(got["/gps/fix"]) >= 3 and len(got["/compass/heading"]) >= 30
    status = got["/status"][-1][2]
    assert status["devices"]["imu440"]["state"] == "ok" and status["devices"]["imu440"]["errors"] == 0


def test_replay_live_refuses_bad_input_in_one_line(capture, tmp_path):
    """--live-allow-remote without --live, a host beyond this machine, a port in use: one line, exit 2,
    and no port link made."""
    ports = tmp_path / "ports"
    base = ["replay", str(capture), "--ports-dir", str(ports)]
    assert "needs --live" in run_fails(*base, "--live-allow-remote")
    assert "--live-allow-remote" in run_fails(*base, "--live", "192.168.1.10:8765")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        assert "cannot serve the view" in run_fails(*base, "--live", f"127.0.0.1:{taken.getsockname()[1]}")
    assert not ports.exists()
