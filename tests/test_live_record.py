"""What a live view does to the recording: nothing. Two real ``navhil log`` processes record the same
device bytes, paced onto ptys of their own on the same schedule, one with ``--live`` and a real
Foxglove WebSocket client subscribed to every channel, one without; their captures hold the same
channels with the same schemas, every byte each device sent on its raw channel, the same decoded
frames, and reads of the same kind (settled, as without a view)."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from drivers import registry
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from hil.vserial import PtyPair, open_paths, start_paced_writer
from tests.live_client import Client, interrupt
from tools.capture.reader import Capture

ROOT = Path(__file__).resolve().parent.parent
FLAGS = {"imu440": "--imu", "superstar2": "--gps", "kvh": "--compass"}
START = 46.0  # s into the drive: past the GPS's time to first fix (firmware_sim.gps_model)
SECONDS = 8.0  # s of the drive streamed
TIME_FIELDS = frozenset({"t", "t_read", "timestamp", "log_time"})  # stamps of a message's arrival
TIMEOUT = 60.0  # s: generous, for a loaded machine; no speed is asserted
SCENARIO = scenario_from_dict({
    "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
    "segments": [{"kind": "standstill", "duration": 20}, {"kind": "accelerate", "speed": 10.0},
                 {"kind": "cruise", "duration": 60}]})


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_open(proc: subprocess.Popen, paths: list[str]) -> None:
    deadline = time.monotonic() + TIMEOUT
    while not set(paths) <= open_paths(proc.pid):
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        assert time.monotonic() < deadline, f"the logger did not open {paths}"
        time.sleep(0.05)


class _Watcher(threading.Thread):
    """A client subscribed to every channel the view offers, reading all it is sent."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.stop = threading.Event()
        self.received: dict[str, int] = {}
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            deadline = time.monotonic() + TIMEOUT
            while True:  # the view listens once the logger has made it
                try:
                    client = Client(self.port)
                    break
                except OSError:
                    assert time.monotonic() < deadline, "the view never listened"
                    time.sleep(0.1)
            with client:
                subscribed: set[str] = set()
                while not self.stop.is_set():
                    if new := sorted(set(client.channels) - subscribed):
                        client.subscribe(new)
                        subscribed.update(new)
                    m = client.recv(0.2)
                    if m is not None:
                        self.received[m.topic] = self.received.get(m.topic, 0) + 1
        except BaseException as e:  # told by the test, not lost in a thread
            self.error = e


@pytest.mark.slow
def test_a_live_run_records_what_a_run_without_the_view_records(tmp_path):
    d = drive(SCENARIO, seed=5)
    streams = {}
    for name in FLAGS:
        sel = [(t - START, b) for t, b in d.streams[name] if START <= t < START + SECONDS]
        streams[name] = ([t for t, _ in sel], [b for _, b in sel])
    runs = {}
    for kind in ("plain", "live"):
        ptys = {name: PtyPair() for name in FLAGS}
        out = tmp_path / f"{kind}.mcap"
        port = _free_port() if kind == "live" else None
        cmd = [sys.executable, "-m", "tools.cli", "log",
               *[a for name, p in ptys.items() for a in (FLAGS[name], p.path)],
               "-o", str(out), "--method", "kf", "--no-setup", "--quiet",
               *(["--live", f"127.0.0.1:{port}"] if port else [])]
        proc = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, text=True)
        runs[kind] = (ptys, out, proc, _Watcher(port) if port else None)
    writers = []
    try:
        for ptys, _, proc, _ in runs.values():
            _wait_open(proc, [p.path for p in ptys.values()])
        for _, _, _, watcher in runs.values():
            if watcher is not None:
                watcher.start()
        time.sleep(1.0)  # both have opened their captures; the client connects as the bytes come
        t0 = time.monotonic() + 0.2
        for ptys, _, _, _ in runs.values():
            writers += [start_paced_writer(ptys[n].master, times, chunks, registry.get(n).baud, t0)
                        for n, (times, chunks) in streams.items()]
        for w in writers:
            w.join(SECONDS + TIMEOUT)
        time.sleep(1.0)  # the last reads are in
        watcher = runs["live"][3]
        assert watcher is not None
        watcher.stop.set()
        watcher.join(TIMEOUT)
        assert watcher.error is None, repr(watcher.error)
        for _, _, proc, _ in runs.values():
            rc = interrupt(proc, TIMEOUT)
            assert rc == 0, proc.stderr.read() if proc.stderr else ""
    finally:
        for w in writers:
            w.terminate()
        for ptys, _, proc, _ in runs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            for p in ptys.values():
                p.close()
    assert watcher.received.get("/imu", 0) > 0 and watcher.received.get("/gps/fix", 0) > 0
    with Capture(runs["plain"][1]) as plain, Capture(runs["live"][1]) as live:
        assert plain.complete and live.complete
        # the same channels with the same schemas (how many reads each raw channel holds depends on
        # when the bytes came: below)
        assert {t: name for t, (name, _) in live.topics().items()} == \
               {t: name for t, (name, _) in plain.topics().items()}
        for name in FLAGS:
            sent = b"".join(streams[name][1])
            assert b"".join(b for _, b in live.raw(name)) == sent
            assert b"".join(b for _, b in plain.raw(name)) == sent
            # settled reads either way: a message in one or two reads, not one every few bytes
            n_live, n_plain = len(list(live.raw(name))), len(list(plain.raw(name)))
            assert n_live <= 1.5 * n_plain + 10, (name, n_live, n_plain)
        for topic in ("/imu", "/gps/fix", "/compass/heading", "/imu440/messages"):
            if topic not in plain.topics():
                continue
            assert [_without_time(m) for _, m in live.decoded(topic)] == \
                   [_without_time(m) for _, m in plain.decoded(topic)], topic


def _without_time(message: object) -> object:
    """A decoded message without what depends on when its bytes arrived (its stamps)."""
    if isinstance(message, dict):
        return {k: v for k, v in message.items() if k not in TIME_FIELDS}
    return tuple((f.name, v) for f, v in message.ListFields()  # type: ignore[attr-defined]
                 if f.name not in TIME_FIELDS)
