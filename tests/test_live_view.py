"""The live view (``navhil log --live``): a real Foxglove WebSocket client (``tests/live_client.py``)
against the view, in this process beside a capture writer and as a real ``navhil log --live``
subprocess recording the simulated rig on ptys. The client subscribes, receives and decodes the
messages with the schemas the server advertised; a stalled client, no client and a client that sends
garbage cost the recording nothing."""

from __future__ import annotations

import itertools
import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from drivers.frames import ImuFrame
from firmware_sim.rig import LiveSim
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from hil.vserial import PtyPair
from tests.live_client import Client, interrupt
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter
from tools.errors import UserError
from tools.logger import live_view
from tools.logger.live_view import QUEUE, LiveView, check_address, parse_address
from tools.logger.status import DeviceState

ROOT = Path(__file__).resolve().parent.parent
NAVHIL = [sys.executable, "-m", "tools.cli"]
FLAGS = {"imu440": "--imu", "superstar2": "--gps", "kvh": "--compass"}
START = 46.0  # s into the drive: past the GPS's time to first fix (firmware_sim.gps_model)
SCENARIO = scenario_from_dict({
    "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
    "segments": [{"kind": "standstill", "duration": 20}, {"kind": "accelerate", "speed": 10.0},
                 {"kind": "cruise", "duration": 120}]})
TIMEOUT = 60.0  # s: generous, for a loaded machine; no speed is asserted


def imu(i: int) -> ImuFrame:
    return ImuFrame("imu440", "S1", 10.0 + i / 100, (0.1, 0.2, 9.8), (0.01, 0.0, -0.01), seq=i)


@pytest.fixture
def view():
    v = LiveView("127.0.0.1", 0)
    yield v
    v.close()


# --- the address ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("text", "expected"), [
    ("127.0.0.1:8765", ("127.0.0.1", 8765)), ("localhost:9000", ("localhost", 9000)),
    ("9001", ("127.0.0.1", 9001)), ("[::1]:8765", ("::1", 8765)), ("127.0.0.1:0", ("127.0.0.1", 0)),
])
def test_addresses_parse(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["", "host", "127.0.0.1:", ":8765", "1.2.3.4:70000", "::1:8765",
                                  "[::1]8765", "a:b"])
def test_a_bad_address_is_a_user_error(text):
    with pytest.raises(UserError, match="give HOST:PORT"):
        parse_address(text)


def test_a_host_beyond_this_machine_needs_allow_remote():
    for host in ("0.0.0.0", "192.168.1.10", "example.org", "::"):
        text = f"[{host}]:8765" if ":" in host else f"{host}:8765"
        with pytest.raises(UserError, match="--live-allow-remote"):
            check_address(text, allow_remote=False)
        assert check_address(text, allow_remote=True)[1] == 8765
    assert check_address("127.0.0.2:1", allow_remote=False) == ("127.0.0.2", 1)


def test_a_port_in_use_is_a_user_error(view):
    with pytest.raises(UserError, match=r"cannot serve the view there \(.*in use"):
        LiveView("127.0.0.1", view.port)


@pytest.mark.parametrize("case", ["in use", "remote", "not an address", "allow-remote alone"])
def test_the_logger_refuses_a_bad_live_address_before_any_port(case, tmp_path):
    """``navhil log`` with a --live it cannot serve: one line, exit 2, no capture, and the device's port
    never opened (nothing was sent to it: the logger pings a device as soon as it opens its port)."""
    with socket.socket() as taken, PtyPair() as pty:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        live = {"in use": ["--live", f"127.0.0.1:{taken.getsockname()[1]}"],
                "remote": ["--live", "0.0.0.0:8765"], "not an address": ["--live", "kvh"],
                "allow-remote alone": ["--live-allow-remote"]}[case]
        r = subprocess.run([*NAVHIL, "log", "--imu", pty.path, "-o", str(tmp_path / "d.mcap"), "--method",
                            "none", *live], cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT)
        os.set_blocking(pty.master, False)
        try:
            sent = os.read(pty.master, 4096)
        except BlockingIOError:
            sent = b""
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("navhil log: "), r.stderr
    assert "--live" in r.stderr
    assert sent == b""
    assert list(tmp_path.iterdir()) == []


def test_the_sdk_answers_a_clients_garbage_and_keeps_it():
    """What the SDK's server itself (foxglove-sdk 0.30.3, the newest release; its Python API has no way
    to disconnect one client) does with a WebSocket client that sends what is no protocol message: an
    error status back for each, and the connection kept. Hence a view that must drop such a client
    cannot leave it to the SDK; an SDK that drops it fails this test."""
    import foxglove

    context = foxglove.Context()
    server = foxglove.start_server(name="sdk garbage", host="127.0.0.1", port=0, context=context)
    try:
        foxglove.Channel("/count", message_encoding="json", schema={"type": "object"}, context=context)
        with Client(server.port) as bad:
            bad.wait_for_topics(["/count"], TIMEOUT)
            for junk in ["garbage{", '{"op": 7}']:
                bad.ws.send(junk)
            bad.ws.send(b"\xff\x00\x01")
            deadline = time.monotonic() + TIMEOUT
            while len(bad.statuses) < 3 and time.monotonic() < deadline:
                bad.recv(0.5)
            assert len(bad.statuses) == 3 and all(st["level"] == 2 for st in bad.statuses), bad.statuses
            assert not bad.closed(2.0)
    finally:
        server.stop()


# --- the tap, in this process --------------------------------------------------------------------
def _wanted(view: LiveView, topic: str) -> None:
    deadline = time.monotonic() + TIMEOUT
    while topic not in view.wanted:
        assert time.monotonic() < deadline, f"{topic} never subscribed"
        time.sleep(0.01)


def test_with_no_client_nothing_is_queued(view, tmp_path):
    """No client subscribed: the tap queues nothing (the SDK would drop it), the capture has all."""
    with CaptureWriter(tmp_path / "a.mcap", tap=view.tap()) as w:
        for i in range(500):
            w.frame(imu(i))
        view.status(time.monotonic(), None, 0, {}, "none", 0)
        assert view.counts()["queued"] == 0
        assert not view.watched
    assert view.counts()["sent"] == view.counts()["dropped"] == 0
    with Capture(tmp_path / "a.mcap") as c:
        assert c.topics()["/imu"][1] == 500


def test_a_client_subscribed_to_one_topic_gets_only_that_one_queued(view, tmp_path):
    """Only the topics some client watches are queued; when it leaves, nothing is."""
    with CaptureWriter(tmp_path / "a.mcap", tap=view.tap()) as w:
        w.frame(imu(0))
        w.log(10.0, "info", "advertised")
        with Client(view.port) as c:
            c.wait_for_topics(["/imu", "/diagnostics"], TIMEOUT)
            c.subscribe(["/diagnostics"])
            _wanted(view, "/diagnostics")
            assert view.watched and "/imu" not in view.wanted
            sent = view.counts()["sent"]
            for i in range(1, 200):
                w.frame(imu(i))
            w.log(11.0, "info", "watched")
            m = c.recv(TIMEOUT)
            assert m is not None and m.topic == "/diagnostics"
            deadline = time.monotonic() + TIMEOUT
            while view.counts()["sent"] == sent:  # counted just after the SDK took it
                assert time.monotonic() < deadline
                time.sleep(0.01)
            assert view.counts()["sent"] - sent == 1  # that message, none of the 199 /imu
        deadline = time.monotonic() + TIMEOUT
        while view.watched:  # the client gone, its subscriptions are
            assert time.monotonic() < deadline
            time.sleep(0.01)
    with Capture(tmp_path / "a.mcap") as c:
        assert c.topics()["/imu"][1] == 200


def test_a_subscribed_topic_s_queue_drops_the_oldest_and_the_tap_returns_at_once(view, tmp_path):
    """A client subscribed, the publisher stopped: the writer never waits; past QUEUE messages the
    oldest are dropped and counted."""
    with CaptureWriter(tmp_path / "a.mcap", tap=view.tap()) as w:
        w.frame(imu(0))
        with Client(view.port) as c:
            c.wait_for_topics(["/imu"], TIMEOUT)
            c.subscribe(["/imu"])
            _wanted(view, "/imu")
            view._closing = True  # the publisher leaves: the queue only fills
            view._wake.set()
            view._thread.join(5)
            assert not view._thread.is_alive()
            for i in range(1, QUEUE + 501):
                w.frame(imu(i))
            w.raw("imu440", 11.0, b"\x55\x55raw bytes")
            assert view.counts()["dropped"] == 500  # the raw channel's message was never queued
            assert view.counts()["queued"] == QUEUE
    with Capture(tmp_path / "a.mcap") as c:
        assert c.topics()["/imu"][1] == QUEUE + 501  # the capture has every one


def test_a_stalled_client_never_blocks_the_writer(view, tmp_path):
    """A client that subscribes and then reads nothing: its TCP buffers and its SDK outbox fill, the
    writer goes on at its pace, the client's oldest messages are dropped (not the writer's time) and
    the SDK's report of it is counted."""
    n = 5000
    big = "x" * 8192  # 40 MB in all: more than the sockets' buffers and the SDK's outbox hold
    with Client(view.port) as stalled:
        stalled.wait_for_topics(["/status"], TIMEOUT)
        done = threading.Event()

        def write() -> None:
            with CaptureWriter(tmp_path / "b.mcap", tap=view.tap()) as w:
                w.log(1.0, "info", big)
                time.sleep(0.5)  # the client sees /diagnostics advertised and subscribes
                for i in range(1, n):
                    w.log(1.0 + i / 100, "info", big)
            done.set()

        threading.Thread(target=write, daemon=True).start()
        stalled.wait_for_topics(["/diagnostics"], TIMEOUT)
        stalled.subscribe(["/diagnostics"])
        assert done.wait(TIMEOUT), "the writer was held up by a client that reads nothing"
        for _ in range(100):  # the publisher hands the rest to the SDK
            if view.counts()["queued"] == 0 and view.counts()["sent"] >= n - view.counts()["dropped"]:
                break
            time.sleep(0.05)
        got = 0
        while stalled.recv(1.0) is not None:
            got += 1
    with Capture(tmp_path / "b.mcap") as c:
        assert c.topics()["/diagnostics"][1] == n
    assert got < n - 1000  # the stalled client lost its oldest messages; the capture lost none
    assert view.counts()["outbox_full"] >= 1


def test_a_later_writer_announces_its_topics_again_harmlessly(view, tmp_path):
    """Two writers one after the other (a capture split into parts) with channel ids of their own: the
    client keeps one channel per topic and gets both writers' messages on it, decoded alike."""
    with Client(view.port) as client:
        with CaptureWriter(tmp_path / "1.mcap", tap=view.tap()) as w1:
            w1.log(1.0, "info", "first part", "navhil")  # /diagnostics takes channel id 1 here
            w1.frame(imu(0))
            client.wait_for_topics(["/imu", "/diagnostics"], TIMEOUT)
            first_id = client.channels["/imu"]["id"]
            client.subscribe(["/imu"])
            time.sleep(0.5)
            w1.frame(imu(1))
            got = [client.recv(TIMEOUT)]
        with CaptureWriter(tmp_path / "2.mcap", tap=view.tap()) as w2:
            w2.frame(imu(2))  # /imu takes channel id 1 in this writer
            w2.log(2.0, "info", "second part", "navhil")
            got.append(client.recv(TIMEOUT))
        assert client.channels["/imu"]["id"] == first_id
        decode = client.decoder("/imu")
        assert [m.topic for m in got if m] == ["/imu", "/imu"]
        assert [decode(m.data).seq for m in got if m] == [1, 2]


def test_status_gives_rates_sizes_and_the_views_counts(view, tmp_path):
    with Client(view.port) as client:
        client.wait_for_topics(["/status"], TIMEOUT)
        client.subscribe(["/status"])
        time.sleep(0.5)
        t = view.started
        view.status(t + 1.0, tmp_path / "x.mcap.part", 1234, {"imu440": DeviceState(100, 0)}, "3d 8 sv", 0)
        view.status(t + 2.0, tmp_path / "x.mcap.part", 2345,
                    {"imu440": DeviceState(200, 2), "kvh": DeviceState(5, 0, "lost")}, "3d 8 sv", 20)
        msgs = [client.recv(TIMEOUT), client.recv(TIMEOUT)]
    decode = client.decoder("/status")
    a, b = (decode(m.data) for m in msgs)
    assert a["devices"]["imu440"] == {"state": "ok", "rate_hz": 100.0, "frames": 100, "errors": 0}
    assert b["devices"]["imu440"]["rate_hz"] == 100.0 and b["devices"]["imu440"]["errors"] == 2
    assert b["devices"]["kvh"]["state"] == "lost"
    assert b["size_bytes"] == 2345 and b["free_bytes"] > 0 and b["solutions"] == 20
    assert b["uptime_s"] == pytest.approx(2.0) and b["view"]["clients"] >= 1
    assert b["view"]["subscriptions"] == 1


# --- the real logger -----------------------------------------------------------------------------
class LiveLogger:
    """``navhil log --live 127.0.0.1:PORT`` on the simulated rig's ptys; its stderr into a file."""

    def __init__(self, sim: LiveSim, out: Path, port: int, *extra: str) -> None:
        self.out = out
        self.err_path = out.with_suffix(".stderr")
        self.err = open(self.err_path, "w")  # closed in stop
        args = [a for name, path in sim.paths.items() for a in (FLAGS[name], str(path))]
        self.proc = subprocess.Popen([*NAVHIL, "log", *args, "-o", str(out), "--method", "none",
                                      "--live", f"127.0.0.1:{port}", *extra],
                                     cwd=ROOT, stdout=subprocess.DEVNULL, stderr=self.err, text=True)

    def stderr(self) -> str:
        return self.err_path.read_text()

    def wait_recording(self) -> None:
        part = self.out.with_name(self.out.name + ".part")
        deadline = time.monotonic() + TIMEOUT
        while not part.exists():
            assert self.proc.poll() is None, self.stderr()
            assert time.monotonic() < deadline, f"no capture after {TIMEOUT} s: {self.stderr()}"
            time.sleep(0.05)

    def stop(self) -> int:
        try:
            return interrupt(self.proc, TIMEOUT)
        finally:
            self.err.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def rig(tmp_path):
    d = drive(SCENARIO, seed=3)
    with LiveSim(tmp_path / "ports") as sim:
        yield sim, d


@pytest.mark.slow
def test_a_client_of_the_real_logger_gets_the_rig_decoded(rig, tmp_path):
    """The logger records the simulated rig and serves it: the client is offered the capture's topics
    with their schemas, subscribes to /imu, /gps/fix and /status, and decodes sane values: gravity on
    the IMU, the drive's position in the fixes, the devices streaming in the status. Raw channels are
    not offered."""
    sim, d = rig
    logger = LiveLogger(sim, tmp_path / "drive.mcap", free_port())
    try:
        sim.run(d, start=START)
        logger.wait_recording()
        port = int(logger.stderr().split("live view on ws://127.0.0.1:")[1].split()[0])
        with Client(port) as client:
            client.wait_for_topics(["/imu", "/gps/fix", "/compass/heading", "/status"], TIMEOUT)
            assert not any(t.endswith("/raw") for t in client.channels)
            assert client.channels["/imu"]["schemaName"] == "navhil.Imu"
            assert client.channels["/gps/fix"]["schemaName"] == "foxglove.LocationFix"
            client.subscribe(["/imu", "/gps/fix", "/status"])
            got: dict[str, list] = {"/imu": [], "/gps/fix": [], "/status": []}
            deadline = time.monotonic() + TIMEOUT
            while (len(got["/gps/fix"]) < 2 or len(got["/status"]) < 2 or len(got["/imu"]) < 200) \
                    and time.monotonic() < deadline:
                m = client.recv(1.0)
                if m is not None:
                    got[m.topic].append(client.decoder(m.topic)(m.data))
    finally:
        rc = logger.stop()
    assert rc == 0, logger.stderr()
    assert len(got["/imu"]) >= 200 and len(got["/gps/fix"]) >= 2 and len(got["/status"]) >= 2
    accel = [math.dist((0, 0, 0), (m.accel.x, m.accel.y, m.accel.z)) for m in got["/imu"]]
    assert all(8.0 < g < 12.0 for g in accel)  # gravity and the drive's few m/s²
    seqs = [m.seq for m in got["/imu"]]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    for fix in got["/gps/fix"]:
        assert fix.latitude == pytest.approx(31.9, abs=0.05)
        assert fix.longitude == pytest.approx(118.8, abs=0.05)
    status = got["/status"][-1]
    assert status["file"].endswith("drive.mcap.part") and status["size_bytes"] > 0
    assert status["devices"]["imu440"]["state"] == "ok" and status["devices"]["imu440"]["rate_hz"] > 50
    assert status["view"]["clients"] >= 1 and status["view"]["subscriptions"] == 3
    with Capture(tmp_path / "drive.mcap") as c:
        assert c.complete
        logged = [m.seq for _, m in c.decoded("/imu")]
    assert set(seqs) <= set(logged)  # what the client got is what the capture holds


@pytest.mark.slow
def test_garbage_from_a_client_does_not_stop_the_recording(rig, tmp_path):
    """Clients that send what is no protocol message while the logger records: a well-formed message
    the view cannot do is answered with an error status (the SDK's way), counted in /status; a client
    whose frame is no protocol message at all (not JSON, an unknown binary opcode) is closed (1008) and
    counted; a connection whose bytes are no WebSocket at all is dropped; the recording goes on, the
    capture is complete with no gap in its IMU counter, a well-behaved client still gets its messages.
    The devices are not set up (``--no-setup``: a device answering commands leaves gaps in its own
    stream), so every gap would be the logger's."""
    sim, d = rig
    logger = LiveLogger(sim, tmp_path / "drive.mcap", free_port(), "--no-setup")
    try:
        sim.run(d, start=START)
        logger.wait_recording()
        port = int(logger.stderr().split("live view on ws://127.0.0.1:")[1].split()[0])
        with Client(port) as good, Client(port) as odd:
            good.wait_for_topics(["/imu", "/status"], TIMEOUT)
            good.subscribe(["/imu", "/status"])
            odd.wait_for_topics(["/imu"], TIMEOUT)
            odd.ws.send('{"op": "subscribe", "subscriptions": "x"}')  # well-formed, but wrong
            deadline = time.monotonic() + TIMEOUT
            while not odd.statuses and time.monotonic() < deadline:
                odd.recv(0.5)
            assert [st["level"] for st in odd.statuses] == [2], odd.statuses
            for junk in ["garbage{", '{"op": 7}', b"\xff\x00\x01"]:
                with Client(port) as bad:
                    bad.wait_for_topics(["/imu"], TIMEOUT)
                    bad.ws.send(junk)
                    assert bad.closed(TIMEOUT) and bad.ws.close_code == 1008, junk
            with socket.create_connection(("127.0.0.1", port)) as raw:  # not a WebSocket at all
                raw.sendall(b"\x16\x03\x01\x02\x00garbage\r\n\r\n" + bytes(range(256)))
                raw.settimeout(TIMEOUT)
                answer = b""
                while chunk := raw.recv(4096):  # until the server hangs up
                    answer += chunk
            assert answer == b"" or answer.startswith(b"HTTP/1.1 400"), answer
            imu, status = [], []
            deadline = time.monotonic() + TIMEOUT
            while (len(imu) < 50 or len(status) < 2) and time.monotonic() < deadline:
                m = good.recv(1.0)
                if m is not None:
                    (imu if m.topic == "/imu" else status).append(m)
            assert len(imu) >= 50
            view = good.decoder("/status")(status[-1].data)["view"]
            assert view["client_errors"] >= 1 and view["clients_dropped"] == 3, view
            assert logger.proc.poll() is None, logger.stderr()
    finally:
        rc = logger.stop()
    assert rc == 0, logger.stderr()
    with Capture(tmp_path / "drive.mcap") as c:
        assert c.complete
        seqs = [m.seq for _, m in c.decoded("/imu")]
    assert len(seqs) > 200
    gaps = [(a, b) for a, b in itertools.pairwise(seqs) if b - a != 1]
    assert not gaps, f"IMU packets lost: {gaps}"


def test_the_layout_names_only_what_the_view_serves():
    """docs/foxglove-layout.json: its panels' topics are the capture's decoded topics and /status."""
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())
    served = {"/imu", "/gps/fix", "/nav/fix", "/nav/pose", "/compass/heading", "/diagnostics",
              live_view.STATUS_TOPIC}
    text = json.dumps(layout["configById"])
    named = {t for t in served if f'"{t}' in text}
    assert {"/imu", "/gps/fix", "/nav/fix", "/compass/heading", "/diagnostics", "/status"} <= named
    assert "/raw" not in text
    panels = set(layout["configById"])

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert set(leaves(layout["layout"])) == panels
