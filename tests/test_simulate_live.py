"""``navhil simulate --live``: the simulated rig on pty ports at stable paths, as the logger meets it: each
device answers the logger's ping (the registry's set-up plan) among its stream, read with the
drivers; the command ends at SIGINT, SIGHUP or at the drive's end and takes its port links with it, and
its device processes end with it, even when it is killed."""

from __future__ import annotations

import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from drivers import ports, registry
from drivers.frames import GpsFrame, HeadingFrame, ImuFrame
from tools.cli import main

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = """
name = "short"
start = {lat = 31.9, lon = 118.8, height = 15.0, heading = 45.0, utc = "2019-05-14T09:00:00Z"}
segments = [{kind = "standstill", duration = 5}, {kind = "accelerate", speed = 10.0},
            {kind = "cruise", duration = 20}]
"""
PORT_LINE = re.compile(r"^\s+(\w+)\s+(\S+)\s+\((\d+) baud, (\S+)\)$")
STREAMED = {"imu440": ImuFrame, "superstar2": GpsFrame, "kvh": HeadingFrame}


class Sim:
    """``navhil simulate --live`` as a subprocess; ``ports`` once it has printed them."""

    def __init__(self, tmp_path: Path, *extra: str) -> None:
        scenario = tmp_path / "short.toml"
        scenario.write_text(SCENARIO)
        self.dir = tmp_path / "ports"
        self.proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "simulate", str(scenario), "--live",
                                      "--ports-dir", str(self.dir), *extra], cwd=ROOT, text=True,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()
        self.ports: dict[str, tuple[Path, int, str]] = {}
        deadline = time.monotonic() + 60
        while True:
            line = self.lines.get(timeout=max(0.0, deadline - time.monotonic()))
            if m := PORT_LINE.match(line):
                self.ports[m[1]] = (Path(m[2]), int(m[3]), m[4])
            if line.startswith("log it with:"):
                self.hint = line
                return

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def end(self, timeout: float = 20) -> tuple[int, str]:
        rc = self.proc.wait(timeout)
        time.sleep(0.1)  # the pump has the last lines
        rest = []
        while not self.lines.empty():
            rest.append(self.lines.get())
        return rc, "\n".join(rest) + self.proc.stderr.read()


def ping(path: Path, device: str, baud: int, seconds: float = 3.0) -> tuple[bool, int]:
    """The logger's ping on ``path``: whether the answer came, and how many streamed frames arrived."""
    plan = registry.get(device).plan
    port = ports.open_serial(str(path), baud)
    reader, dec = ports.TimedReader(port, baud), plan.decoder(baud)
    try:
        port.write(plan.ping.data)
        answered, streamed = False, 0
        for data, t in reader.chunks(time.monotonic() + seconds):
            for f in dec.feed(data, t):
                answered |= plan.ping.reply(f) is True
                streamed += isinstance(f, STREAMED[device])
            if answered and streamed >= 2:
                break
        assert dec.stats.checksum_errors == 0
        return answered, streamed
    finally:
        port.close()


def test_devices_on_stable_paths_answer_the_loggers_ping_until_sigint(tmp_path: Path) -> None:
    sim = Sim(tmp_path)
    try:
        assert set(sim.ports) == {"imu440", "superstar2", "kvh"}
        for device, (path, baud, tty) in sim.ports.items():
            assert path == sim.dir / device and path.is_symlink() and str(path.resolve()) == tty
            assert baud == registry.get(device).baud
            answered, streamed = ping(path, device, baud)
            assert answered and streamed >= 2, (device, streamed)
        assert f"--imu {sim.dir / 'imu440'}" in sim.hint and f"--compass {sim.dir / 'kvh'}" in sim.hint
        sim.proc.send_signal(signal.SIGINT)
        rc, out = sim.end()
    finally:
        sim.proc.kill()
    assert rc == 0, out
    assert "simulate: stopped" in out and "Traceback" not in out
    assert list(sim.dir.iterdir()) == []


def test_ends_with_the_drive(tmp_path: Path) -> None:
    sim = Sim(tmp_path, "--duration", "4", "--start", "2", "--speed", "2")  # 2 s of drive at 2x: about 1 s
    try:
        answered, streamed = ping(sim.ports["kvh"][0], "kvh", 4800, seconds=0.5)
        assert answered and streamed >= 2
        rc, out = sim.end()
    finally:
        sim.proc.kill()
    assert rc == 0 and "the drive has ended" in out, out  # not stopped: it ended by itself
    assert list(sim.dir.iterdir()) == []


def test_bad_live_options_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    scenario = tmp_path / "short.toml"
    scenario.write_text(SCENARIO)
    for extra, words in ((["--speed", "3"], "kvh's packets need 119%"), (["--start", "99"], "--start must"),
                         (["-o", str(tmp_path / "x.mcap")], "either -o")):
        assert main(["simulate", str(scenario), "--live", "--duration", "10", *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words in err, err


def _alive(p: psutil.Process) -> bool:
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _gone(procs: list[psutil.Process], timeout: float = 20.0) -> list[psutil.Process]:
    """The processes of ``procs`` still running after ``timeout`` s (an orphan's zombie counts as gone:
    in a container nobody may reap it)."""
    deadline = time.monotonic() + timeout
    while (left := [p for p in procs if _alive(p)]) and time.monotonic() < deadline:
        time.sleep(0.05)
    return left


def _devices(sim: Sim) -> list[psutil.Process]:
    """The device processes of ``sim`` once all three run (they start after the ports are printed)."""
    deadline = time.monotonic() + 30
    while len(children := psutil.Process(sim.proc.pid).children(recursive=True)) < 3:
        assert time.monotonic() < deadline and sim.proc.poll() is None, "the devices did not start"
        time.sleep(0.02)
    assert len(children) == 3
    return children


def test_sigkill_takes_the_devices_with_it(tmp_path: Path) -> None:
    sim = Sim(tmp_path)
    try:
        devices = _devices(sim)
        sim.proc.kill()
        sim.proc.wait(20)
        assert _gone(devices) == []
    finally:
        sim.proc.kill()


def test_a_device_ends_at_its_own_sigterm_and_sighup_stops_the_rig(tmp_path: Path) -> None:
    sim = Sim(tmp_path)
    try:
        devices = _devices(sim)
        devices[0].send_signal(signal.SIGTERM)
        assert _gone(devices[:1]) == []
        assert sim.proc.poll() is None and all(_alive(p) for p in devices[1:])  # the others go on
        sim.proc.send_signal(signal.SIGHUP)
        rc, out = sim.end()
    finally:
        sim.proc.kill()
    assert rc == 0, out
    assert "simulate: stopped" in out and "Traceback" not in out
    assert _gone(devices) == []
    assert list(sim.dir.iterdir()) == []
