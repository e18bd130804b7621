"""``navhil log`` as it runs on the rig: a real logger process reading pty ports that real device bytes
arrive on (the simulated firmware answering commands, or a paced writer streaming a drive's packets),
stopped by SIGINT, SIGKILL or a full disk, and its capture read back.

Ports are symlinks to the pty slaves (as socat's ``link=`` makes them), so a port can go away and come
back at the same name. Timing is asserted only with wide margins.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import math
import multiprocessing as mp
import os
import random
import select
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from drivers import j1939, registry
from drivers.frames import GpsFrame, HeadingFrame, ImuFrame
from drivers.imu440.messages import FIELD_BAUD, FIELD_PACKET_TYPE, FIELD_RATE_DIVIDER
from firmware_sim import live
from firmware_sim.devices import Imu440, Kvh, Superstar2
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from fusion import navigator
from hil.canlink import SlcanHub
from hil.vserial import PtyPair, open_paths, write_paced
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter
from tools.cli import build_parser
from tools.cli import main as cli_main
from tools.cli.commands.log import session_from
from tools.errors import UserError
from tools.logger import config as log_config
from tools.logger.recorder import PortSpec, Recorder, make_navigator

ROOT = Path(__file__).resolve().parent.parent
NAVHIL = [sys.executable, "-m", "tools.cli"]
FLAGS = {"imu440": "--imu", "superstar2": "--gps", "kvh": "--compass"}
SCENARIO = scenario_from_dict({
    "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
    "segments": [{"kind": "standstill", "duration": 3}, {"kind": "accelerate", "speed": 10.0},
                 {"kind": "cruise", "duration": 60}]})
DRIVE = drive(SCENARIO, seed=7)
BAUD = {name: registry.get(name).baud for name in FLAGS}


class Port:
    """A pty pair whose slave is reached through a symlink that survives the pair: ``replace`` makes a
    new pair at the same name, as a USB adapter plugged in again."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.pty = PtyPair()
        self._point()
        ALL_PORTS.append(self)

    def _point(self) -> None:
        tmp = self.link.with_name(self.link.name + ".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(self.pty.path)
        os.replace(tmp, self.link)

    def replace(self) -> None:
        self.pty = PtyPair()
        self._point()

    def close(self) -> None:
        self.pty.close()
        if self in ALL_PORTS:
            ALL_PORTS.remove(self)


ALL_PORTS: list[Port] = []  # every open test port, so that a writer process can close the others


@pytest.fixture
def ports(tmp_path):
    made = {name: Port(tmp_path / name) for name in FLAGS}
    yield made
    for p in made.values():
        p.close()


def stream(device: str, start: float = 0.0, end: float = 3.0) -> tuple[list[float], list[bytes]]:
    """The drive's writes of ``device`` with first byte in [start, end) s, times from ``start``."""
    sel = [(t - start, b) for t, b in DRIVE.streams[device] if start <= t < end]
    return [t for t, _ in sel], [b for _, b in sel]


def start_logger(ports: dict[str, Port], out: Path, *extra: str) -> subprocess.Popen:
    args = [a for name, p in ports.items() for a in (FLAGS[name], str(p.link))]
    proc = subprocess.Popen([*NAVHIL, "log", *args, "-o", str(out), *extra], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_open(proc, [p.pty.path for p in ports.values()])
    return proc


def wait_open(proc: subprocess.Popen, paths: list[str], timeout: float = 60.0) -> None:
    """Until ``proc`` holds every port open (pyserial flushes the input when it opens a port, so bytes
    written before that would be lost)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1]
        if set(paths) <= open_paths(proc.pid):
            time.sleep(0.1)
            return
        time.sleep(0.05)
    raise AssertionError(f"the logger did not open {paths}")


def wait_drained(port: Port, timeout: float = 10.0) -> None:
    """Until the logger has read every byte written to ``port`` (none left in the slave's input queue)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if struct.unpack("i", fcntl.ioctl(port.pty.slave, termios.FIONREAD, b"\0\0\0\0"))[0] == 0:
            time.sleep(0.1)  # and handed it on
            return
        time.sleep(0.02)
    raise AssertionError(f"the logger left bytes unread on {port.link}")


def stop_logger(proc: subprocess.Popen, sig: int = signal.SIGINT) -> tuple[int, str]:
    """Send ``sig`` and wait for the logger's end; one that does not end is killed, so that it cannot
    go on reopening its port's path and take the ptys of the tests after it."""
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return proc.returncode, err


def _write_alone(fd: int, others: list[int], *args) -> None:
    for other in others:  # a forked child holds every fd: keep only its own port's master
        os.close(other)
    write_paced(fd, *args)


def write_streams(ports: dict[str, Port], streams: dict[str, tuple[list[float], list[bytes]]],
                  lead: float = 0.1) -> tuple[float, list]:
    """A paced writer process per device (``hil.vserial.write_paced``) that holds no other port, so
    closing a port in the test really takes it away."""
    t0 = time.monotonic() + lead
    ctx = mp.get_context("fork")
    procs = []
    for name, (times, chunks) in streams.items():
        fd = ports[name].pty.master
        others = [f for p in ALL_PORTS for f in (p.pty.master, p.pty.slave) if f != fd]
        proc = ctx.Process(target=_write_alone, args=(fd, others, times, chunks, BAUD[name], t0), daemon=True)
        proc.start()
        procs.append(proc)
    return t0, procs


def log_metadata(path: Path) -> dict:
    with open(path, "rb") as f:
        for m in make_reader(f).iter_metadata():
            if m.name == "log":
                return {k: json.loads(v) for k, v in m.metadata.items()}
    raise AssertionError("no log metadata")


def decoded_frames(data: bytes, device: str) -> list:
    dec = registry.get(device).decoder(BAUD[device])
    return dec.feed(data) + dec.finish()


def untimed(frames: list) -> list:
    return [dataclasses.replace(f, t=None) for f in frames]


def test_three_streaming_devices_recorded_bit_exact(ports, tmp_path):
    """Units stuck streaming (no answer to commands): found streaming, recorded byte for byte, decoded."""
    out = tmp_path / "drive.mcap"
    streams = {name: stream(name, 0.0, 3.0) for name in FLAGS}
    proc = start_logger(ports, out, "--method", "none")
    t0, writers = write_streams(ports, streams)
    for w in writers:
        w.join(10)
    time.sleep(1.5)  # the slowest probe (the GPS's) is over
    for p in ports.values():
        wait_drained(p)
    rc, err = stop_logger(proc)
    assert rc == 0, err
    assert out.exists() and not out.with_name(out.name + ".part").exists()
    with Capture(out) as c:
        assert c.complete
        for name, (_, chunks) in streams.items():
            sent = b"".join(chunks)
            got = b"".join(d for _, d in c.raw(name))
            assert got == sent, name
            assert c.devices[name]["setup"]["state"] == "streaming", err
        live_imu = [m for _, m in c.decoded("/imu")]
        assert len(live_imu) == len(streams["imu440"][1])
        assert [m.seq for m in live_imu] == [f.seq for f in decoded_frames(b"".join(streams["imu440"][1]),
                                                                          "imu440")]
        # the live channels are what a batch decode of the raw channels gives
        batch = [f for f in c.frames() if isinstance(f, ImuFrame)]
        live_t = [(m.timestamp.seconds * 10**9 + m.timestamp.nanos - c.origin_ns) / 1e9 for m in live_imu]
        assert [f.t for f in batch] == pytest.approx(live_t, abs=2e-9)
        imu_t = [f.t for f in batch]
        assert imu_t[0] >= t0 - 0.05 and imu_t[-1] <= t0 + 3.0 + 0.5
        headings = [f for f in c.frames(["kvh"]) if isinstance(f, HeadingFrame)]
        assert untimed(headings) == untimed(decoded_frames(b"".join(streams["kvh"][1]), "kvh"))
        gps = [f for f in c.frames(["superstar2"]) if isinstance(f, GpsFrame)]
        assert len(gps) == len(streams["superstar2"][1]) >= 2
        assert c.topics()["/compass/heading"][1] == len(headings)
    assert "streams valid packets" in err and "does not answer" in err
    assert "imu440" in err and " Hz" in err  # status lines
    assert "faster than its line rate" not in err  # paced at their bauds: no port looks too fast


def test_configuration_round_trip_with_the_simulated_firmware(ports, tmp_path):
    """Devices that power up quiet or at other rates come out of setup as the rig runs them."""
    rig = DRIVE.rig()
    s2 = int.from_bytes(b"S2", "big")
    rig["imu440"] = Imu440(DRIVE.imu, {FIELD_RATE_DIVIDER: 4, FIELD_PACKET_TYPE: s2})  # 25 Hz S2
    rig["superstar2"] = Superstar2(DRIVE.gps, DRIVE.utc0, outputs={})  # polled: sends nothing by itself
    rig["kvh"] = Kvh(DRIVE.compass, rate=60)
    sim = live.start(rig, {name: p.pty.master for name, p in ports.items()})
    out = tmp_path / "drive.mcap"
    try:
        proc = start_logger(ports, out, "--method", "none", "--duration", "6")
        _, err = proc.communicate(timeout=40)
    finally:
        sim.stop()
    assert proc.returncode == 0, err
    with Capture(out) as c:
        for name in FLAGS:
            setup = c.devices[name]["setup"]
            assert setup["state"] == "answered" and setup["configured"], (name, setup)
            assert all(outcome == "ok" for _, outcome in setup["steps"])
        diag = [m.message for _, m in c.decoded("/diagnostics")]
        frames = list(c.frames())
    assert sum("configured" in d for d in diag) == 3
    # after setup: S1 at 100 Hz, #20 at 1 Hz, HDM at 10 Hz (rates over the last 3 s, wide margins)
    t_end = max(f.t for f in frames)
    tail = [f for f in frames if f.t > t_end - 3.0]
    imu = [f for f in tail if isinstance(f, ImuFrame)]
    assert {f.kind for f in imu} == {"S1"} and 250 <= len(imu) <= 320
    assert 2 <= sum(isinstance(f, GpsFrame) and f.kind == "ss2-20" for f in tail) <= 4
    assert 25 <= sum(isinstance(f, HeadingFrame) for f in tail) <= 33
    assert "answered at 115200 baud" in err
    assert "faster than its line rate" not in err


def test_a_unit_answering_at_a_baud_its_bytes_outrun_is_reported_once_after_setup(tmp_path):
    """A pty carries the simulated IMU-440's bytes at its 115200 pace whatever the port is set to, so
    the unit answers a logger told 9600 baud and streams 100 Hz of S1 there, three times what 9600
    carries: once set up, one warning; the drive keeps its length; the batch decode is the live one."""
    port = Port(tmp_path / "imu440")
    sim = live.start({"imu440": Imu440(DRIVE.imu)}, {"imu440": port.pty.master})
    out = tmp_path / "drive.mcap"
    try:
        t_launch = time.monotonic()
        proc = start_logger({"imu440": port}, out, "--method", "none", "--imu-baud", "9600",
                            "--duration", "6")
        _, err = proc.communicate(timeout=40)
        t_exit = time.monotonic()
    finally:
        sim.stop()
        port.close()
    assert proc.returncode == 0, err
    assert "imu440: answered at 9600 baud; configured" in err
    with Capture(out) as c:
        diag = [(t, m.message) for t, m in c.decoded("/diagnostics")]
        live_t = [(m.timestamp.seconds * 10**9 + m.timestamp.nanos - c.origin_ns) / 1e9
                  for _, m in c.decoded("/imu")]
        batch = [f.t for f in c.frames() if isinstance(f, ImuFrame)]
        reads = list(c.reads("imu440"))
    configured = [t for t, m in diag if m.startswith("imu440: answered")]
    warned = [(t, m) for t, m in diag if "faster than its line rate" in m]
    assert len(configured) == 1 and len(warned) == 1 and warned[0][0] > configured[0]
    assert "that 9600 baud carries" in warned[0][1]
    assert [line for line in err.splitlines() if "faster than its line rate" in line] == \
        [f"navhil log: {warned[0][1]}"]
    assert batch == pytest.approx(live_t, abs=2e-9)
    # every stamp within the logger's life (the line time at 9600 put them 3 times as far apart)
    assert t_launch < reads[0][0] and all(t <= t_read for t, t_read, _ in reads) and reads[-1][1] < t_exit
    assert t_launch < live_t[0] and live_t[-1] < t_exit


def _baud_code(baud: int) -> int:
    return getattr(termios, f"B{baud}")


def uart(device_fd: int, host: Port, device_baud: int, stop: threading.Event) -> None:
    """The wire between a device's pty and the host's port (whichever pty ``host`` has now: unplugged,
    the bytes go nowhere): bytes cross only when the host's port is set to the device's baud; at any
    other rate each byte arrives as a wrong one, as a UART mis-set reads it."""
    rng = random.Random(1)
    os.set_blocking(device_fd, False)
    while not stop.is_set():
        master = host.pty.master
        try:
            os.set_blocking(master, False)
            ready, _, _ = select.select([device_fd, master], [], [], 0.02)
            match = termios.tcgetattr(master)[4] == _baud_code(device_baud)
        except (OSError, ValueError, termios.error):  # unplugged at this moment
            time.sleep(0.01)
            continue
        for fd in ready:
            try:
                data = os.read(fd, 4096)
            except OSError:
                continue
            if not match:
                data = bytes(rng.randrange(256) for _ in data)
            try:
                os.write(master if fd == device_fd else device_fd, data)
            except OSError:
                pass


def test_baud_search_finds_a_device_at_another_rate(tmp_path):
    """An IMU-440 left at 57600 baud answers the logger, configured for 115200, once it tries 57600."""
    host = Port(tmp_path / "imu440")
    dev = PtyPair()
    imu = Imu440(DRIVE.imu, {FIELD_BAUD: 3})  # code 3: 57600 (docs/devices.md#imu-440-commands-and-fields)
    assert imu.baud == 57600
    stop = threading.Event()
    wire = threading.Thread(target=uart, args=(dev.slave, host, 57600, stop), daemon=True)
    wire.start()
    sim = live.start({"imu440": imu}, {"imu440": dev.master})
    out = tmp_path / "drive.mcap"
    try:
        proc = start_logger({"imu440": host}, out, "--method", "none", "--duration", "4")
        _, err = proc.communicate(timeout=40)
    finally:
        sim.stop()
        stop.set()
        wire.join(2)
        dev.close()
        host.close()
    assert proc.returncode == 0, err
    assert "answered at 57600 baud (configured 115200)" in err
    with Capture(out) as c:
        assert c.devices["imu440"]["baud"] == 57600
        assert [s[0] for s in c.devices["imu440"]["setup"]["steps"]][:1] == ["set S1 at 100 Hz (SF)"]
        imu = [f for f in c.frames() if isinstance(f, ImuFrame)]
    assert len(imu) > 100


def test_a_device_back_after_a_loss_is_configured_again_and_a_silent_one_is_recorded_as_such(tmp_path):
    """The IMU-440's adapter is unplugged and plugged in again: the logger reopens it and sends its
    configuration again (a unit may have restarted meanwhile). The compass port never says anything."""
    dev = PtyPair()
    sim = live.start({"imu440": Imu440(DRIVE.imu)}, {"imu440": dev.master})  # forked before the host ports
    host, compass = Port(tmp_path / "imu440"), Port(tmp_path / "kvh")
    stop = threading.Event()
    wire = threading.Thread(target=uart, args=(dev.slave, host, 115200, stop), daemon=True)
    wire.start()
    out = tmp_path / "drive.mcap"
    try:
        proc = start_logger({"imu440": host, "kvh": compass}, out, "--method", "none")
        time.sleep(4.0)
        host.close()
        time.sleep(1.0)
        host.replace()
        wait_open(proc, [host.pty.path])
        time.sleep(2.0)
        rc, err = stop_logger(proc)
    finally:
        sim.stop()
        stop.set()
        wire.join(2)
        for p in (dev, host, compass):
            p.close()
    assert rc == 0, err
    with Capture(out) as c:
        diag = [(t, m.message) for t, m in c.decoded("/diagnostics")]
        assert c.devices["kvh"]["setup"]["state"] == "silent"
        assert list(c.raw("kvh")) == []
        imu_t = [f.t for f in c.frames(["imu440"]) if isinstance(f, ImuFrame)]
    configured = [t for t, m in diag if m.startswith("imu440: answered") and "; configured:" in m]
    back = [t for t, m in diag if m.startswith("imu440: port") and "back after" in m]
    assert len(back) == 1 and len(configured) == 2 and configured[1] > back[0]
    assert any("kvh: no answer and no valid packets" in m for _, m in diag)
    assert sum(t > configured[1] for t in imu_t) > 50  # streaming again
    assert "kvh 0.0 Hz SILENT" in err


def test_a_port_lost_during_setup_is_set_up_when_it_returns(tmp_path):
    gps = Port(tmp_path / "superstar2")
    out = tmp_path / "drive.mcap"
    proc = start_logger({"superstar2": gps}, out, "--method", "none")
    time.sleep(1.5)  # searching the bauds of a port that says nothing
    gps.close()
    time.sleep(0.5)
    gps.replace()
    times, chunks = stream("superstar2", 0.0, 6.0)
    _, [writer] = write_streams({"superstar2": gps}, {"superstar2": (times, chunks)}, lead=0.5)
    writer.join(15)
    rc, err = stop_logger(proc)
    gps.close()
    assert rc == 0, err
    with Capture(out) as c:
        assert c.devices["superstar2"]["setup"]["state"] == "interrupted"
        diag = [m.message for _, m in c.decoded("/diagnostics")]
        fixes = [f for f in c.frames() if isinstance(f, GpsFrame)]
    assert diag[0].startswith("superstar2: port lost during setup")
    assert any(m.startswith("superstar2: streams valid packets at 19200 baud") for m in diag[1:])
    assert log_metadata(out)["setup"]["superstar2"]["state"] == "streaming"
    assert len(fixes) >= 4


def test_port_lost_and_back_records_the_gap_and_resumes(ports, tmp_path):
    out = tmp_path / "drive.mcap"
    first, second = stream("imu440", 0.0, 1.5), stream("imu440", 3.0, 4.5)
    others = {name: stream(name, 0.0, 5.0) for name in ("superstar2", "kvh")}
    proc = start_logger(ports, out, "--method", "none", "--no-setup")
    _, writers = write_streams(ports, {"imu440": first, **others})
    writers[0].join(5)
    wait_drained(ports["imu440"])  # the logger has read the first part
    t_lost = time.monotonic()
    ports["imu440"].close()  # the adapter is unplugged
    time.sleep(1.0)
    ports["imu440"].replace()  # and plugged in again, at the same name
    t_back = time.monotonic()
    wait_open(proc, [ports["imu440"].pty.path])
    _, [again] = write_streams({"imu440": ports["imu440"]}, {"imu440": second})
    again.join(5)
    for w in writers[1:]:
        w.join(10)
    time.sleep(0.5)
    rc, err = stop_logger(proc)
    assert rc == 0, err
    with Capture(out) as c:
        raw = b"".join(d for _, d in c.raw("imu440"))
        assert raw == b"".join(first[1]) + b"".join(second[1])
        assert b"".join(d for _, d in c.raw("kvh")) == b"".join(others["kvh"][1])
        diag = [(t, m.message) for t, m in c.decoded("/diagnostics")]
        headings = [f.t for f in c.frames(["kvh"]) if isinstance(f, HeadingFrame)]
    lost = [t for t, m in diag if m.startswith("imu440: port lost")]
    back = [t for t, m in diag if m.startswith("imu440: port") and "back after" in m]
    assert len(lost) == 1 and len(back) == 1
    assert t_lost - 0.5 < lost[0] < t_lost + 2.0 and t_back - 0.5 < back[0] < t_back + 3.0
    [gap] = log_metadata(out)["gaps"]
    assert gap["device"] == "imu440" and 0.5 < gap["seconds"] < 3.0
    # the compass kept logging through the gap
    assert sum(lost[0] < t < back[0] for t in headings) >= 5
    assert "port lost" in err and "back after" in err


def test_garbage_costs_only_the_packets_it_touched(ports, tmp_path):
    times, chunks = stream("imu440", 0.0, 2.0)
    rng = random.Random(3)
    hit = set(rng.sample(range(len(chunks)), 20))
    damaged = []
    for k, c in enumerate(chunks):
        if k in hit:  # a burst of noise over part of the packet (same length, so the timing holds)
            a = rng.randrange(len(c) - 4)
            c = c[:a] + rng.randbytes(4) + c[a + 4:]
        damaged.append(c)
    noise = {k: rng.randbytes(rng.randrange(1, 12)) for k in rng.sample(range(len(chunks)), 20)}
    damaged = [c + noise.get(k, b"") for k, c in enumerate(damaged)]  # and noise between packets
    out = tmp_path / "drive.mcap"
    proc = start_logger({"imu440": ports["imu440"]}, out, "--method", "none", "--no-setup")
    _, writers = write_streams(ports, {"imu440": (times, damaged)})
    writers[0].join(10)
    wait_drained(ports["imu440"])
    rc, err = stop_logger(proc, signal.SIGTERM)
    assert rc == 0, err
    sent = decoded_frames(b"".join(chunks), "imu440")
    with Capture(out) as c:
        assert b"".join(d for _, d in c.raw("imu440")) == b"".join(damaged)
        got = [m.seq for _, m in c.decoded("/imu")]
    assert got == [f.seq for k, f in enumerate(sent) if k not in hit]


def test_sigkill_then_recover_keeps_everything_flushed(ports, tmp_path):
    out = tmp_path / "drive.mcap"
    part = out.with_name(out.name + ".part")
    times, chunks = stream("imu440", 0.0, 8.0)
    proc = start_logger({"imu440": ports["imu440"]}, out, "--method", "none", "--no-setup")
    t0, writers = write_streams(ports, {"imu440": (times, chunks)})
    time.sleep(3.5)
    t_kill = time.monotonic()
    proc.kill()
    proc.wait(10)
    writers[0].kill()
    assert part.exists() and not out.exists()
    fixed = tmp_path / "fixed.mcap"
    r = subprocess.run([*NAVHIL, "recover", str(part), "-o", str(fixed)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "recovered" in r.stderr and "/imu440/raw" in r.stderr
    with Capture(fixed) as c:
        assert c.complete
        raw = b"".join(d for _, d in c.raw("imu440"))
        imu = [f for f in c.frames() if isinstance(f, ImuFrame)]
        assert c.devices["imu440"]["port"] == str(ports["imu440"].link)
    sent = b"".join(chunks)
    assert sent.startswith(raw)
    # flushed once a second: at most about two seconds of data may be missing (wide margin)
    must_have = sum(len(b) for t, b in zip(times, chunks, strict=True) if t0 + t < t_kill - 2.5)
    assert len(raw) >= must_have > 0
    assert len(imu) >= must_have // 31


def test_disk_full_stops_with_one_line_and_keeps_the_flushed_part(ports, small_disk, tmp_path):
    out = small_disk / "drive.mcap"
    part = out.with_name(out.name + ".part")
    streams = {name: stream(name, 0.0, 30.0) for name in FLAGS}
    proc = start_logger(ports, out, "--method", "none", "--no-setup", "--quiet")
    _, writers = write_streams(ports, streams)
    try:
        _, err = proc.communicate(timeout=30)
    finally:
        for w in writers:
            w.kill()
    assert proc.returncode != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0] and "navhil recover" in lines[0], err
    assert part.exists() and not out.exists()
    fixed = tmp_path / "fixed.mcap"
    r = subprocess.run([*NAVHIL, "recover", str(part), "-o", str(fixed)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    with Capture(fixed) as c:
        raw = b"".join(d for _, d in c.raw("imu440"))
    sent = b"".join(streams["imu440"][1])
    assert len(raw) > 31 * 50 and sent.startswith(raw)


def _listen(bus, until: float, got: list) -> None:
    while time.monotonic() < until:
        msg = bus.recv(0.1)
        if msg is not None:
            got.append(msg)


def test_live_fusion_to_nav_and_j1939_out_with_can_recorded(ports, tmp_path):
    """Past the GPS's first fix: /nav/* at 20 Hz, the same solutions a batch run over the capture gives;
    VP1 + VDS per solution and ARI + ACCS per IMU sample on the output bus; a J1939 IMU on the input
    bus recorded to /can/raw and decoded, but not fused (the IMU-440 drives the INS)."""
    out = tmp_path / "drive.mcap"
    streams = {name: stream(name, 46.0, 50.0) for name in FLAGS}
    samples = [ImuFrame("j1939:0x90", "ARI+ACCS", None, (0.1, 0.2 + 0.01 * k, 9.7), (0.01, 0.0, -0.02))
               for k in range(50)]
    can_sent = [m for f in samples for m in j1939.imu_messages(f, source=0x90)]
    with SlcanHub(2) as bus_in, SlcanHub(2) as bus_out:
        proc = start_logger(ports, out, "--method", "kf", "--can", f"slcan:{bus_in.paths[0]}@500000",
                            "--can-out", f"slcan:{bus_out.paths[0]}@500000")
        wait_open(proc, [os.ttyname(bus_in.ptys[0].slave), os.ttyname(bus_out.ptys[0].slave)])
        time.sleep(3.0)  # python-can's slcan waits 2 s after opening before it opens the channel
        listener, sender = bus_out.bus(1), bus_in.bus(1)
        got: list = []
        t0, writers = write_streams(ports, streams)
        listening = threading.Thread(target=_listen, args=(listener, t0 + 5.0, got))
        listening.start()
        for k, m in enumerate(can_sent):
            sender.send(m)
            if k % 2:  # a unit sends its ARI + ACCS pair back to back, 100 pairs a second
                time.sleep(0.01)
        for w in writers:
            w.join(10)
        listening.join(10)
        rc, err = stop_logger(proc)
        listener.shutdown()
        sender.shutdown()
    assert rc == 0, err
    with Capture(out) as c:
        nav = c.solutions("kf")
        frames = list(c.frames())
        can_raw = list(c.raw("can"))
        topics = c.topics()
    assert 40 <= len(nav) and np.all(np.diff(nav["t"]) > 0)
    # epochs of 5 stamped samples: 20 Hz (a loaded machine delivers the reads in bursts, and the stamps,
    # rebuilt from the bytes' line times, move by a few ms; 10 or 40 Hz would still stand out)
    assert np.median(np.diff(nav["t"])) == pytest.approx(0.05, abs=0.006)
    # batch: the same Navigator.step over the capture's frames, as an evaluation runs it
    fused = [f for f in frames if not (isinstance(f, ImuFrame) and f.device.startswith("j1939"))]
    batch = navigator.run("kf", fused)
    assert len(batch) == len(nav)
    np.testing.assert_allclose(batch["lat"], nav["lat"], atol=1e-9)
    np.testing.assert_allclose(batch["lon"], nav["lon"], atol=1e-9)
    np.testing.assert_allclose(batch["heading"], nav["heading"], atol=1e-6)
    # the input bus: every frame recorded, decoded into J1939 IMU samples
    assert len(can_raw) == len(can_sent) and topics["/can/raw"][1] == len(can_sent)
    # pairs are joined by arrival time (5 ms window): on a loaded machine one may be stamped apart
    assert 45 <= sum(isinstance(f, ImuFrame) and f.device == "j1939:0x90" for f in frames) <= 50
    # the output bus: per solution VP1 + VDS, per IMU-440 sample ARI + ACCS
    pgns: dict[int, int] = {}
    for m in got:
        pgn = (m.arbitration_id >> 8) & 0x3FFFF
        pgns[pgn] = pgns.get(pgn, 0) + 1
    n_imu = len(streams["imu440"][1])
    assert pgns.get(0xFEF3) == pgns.get(0xFEE8) and len(nav) - 5 <= pgns[0xFEF3] <= len(nav)
    assert pgns.get(0xF02A) == pgns.get(0xF02D) and n_imu - 5 <= pgns[0xF02A] <= n_imu
    vp1 = [f for m in got for f in j1939.Decoder().feed_message(m) if f.kind == "VP1"]
    np.testing.assert_allclose([f.lat for f in vp1], nav["lat"][:len(vp1)], atol=math.radians(2e-7))


def test_bad_config_is_one_line(tmp_path, capsys):
    cfg = tmp_path / "rig.toml"
    cfg.write_text('[imu]\nport = "/dev/null"\nrate_hz = "fast"\n')
    assert cli_main(["log", "--config", str(cfg), "-o", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "rate_hz must be a number" in err and str(cfg) in err


def _session(tmp_path, *argv):
    args = build_parser().parse_args(["log", *argv])
    return session_from(args, log_config.load(args.config) if args.config else {})


def test_config_file_and_options_over_it(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text(f"""
output = "{tmp_path / 'from-config.mcap'}"
duration = 600
method = "ukf"
declination_deg = -4.5
mounting = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
[imu]
port = "/dev/ttyUSB0"
baud = 57600
rate_hz = 50
[gps]
port = "/dev/ttyUSB1"
[compass]
port = "/dev/ttyUSB2"
rate_hz = 1
[can]
bus = "virtual:rig"
""")
    session, method = _session(tmp_path, "--config", str(cfg), "--imu-baud", "115200", "--gps", "/dev/ttyS4",
                               "-o", str(tmp_path / "cli.mcap"), "--duration", "5")
    assert method == "ukf" and session.output == tmp_path / "cli.mcap" and session.duration == 5
    assert session.devices["imu440"] == PortSpec("/dev/ttyUSB0", 115200, 50.0)
    assert session.devices["superstar2"] == PortSpec("/dev/ttyS4", 19200, 1.0)
    assert session.devices["kvh"] == PortSpec("/dev/ttyUSB2", 4800, 1.0)
    assert session.can == "virtual:rig" and session.can_out is None and session.setup
    assert session.metadata["fusion"] == {"method": "ukf", "mounting": [[1, 0, 0], [0, -1, 0], [0, 0, -1]],
                                          "declination_deg": -4.5}


@pytest.mark.parametrize(("text", "words"), [
    ('mounting = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]\n', "3x3 rotation matrix"),  # a mirror
    ("[imu]\nrate = 100\n", "unknown key 'rate'"),
    ("[imu]\nport = 3\n", "port must be a string"),
    ("[imu\nport = 'x'\n", "not valid TOML"),
    ("[imu]\nport = '/dev/ttyUSB0'\nrate_hz = 30\n", "runs at 100, 50, 25"),
])
def test_bad_config_says_what_is_wrong(tmp_path, text, words):
    cfg = tmp_path / "rig.toml"
    cfg.write_text(text)
    with pytest.raises(UserError, match=words):
        _session(tmp_path, "--config", str(cfg), "-o", str(tmp_path / "x.mcap"))


def test_an_existing_drive_or_an_unrecovered_part_is_not_overwritten(tmp_path):
    out = tmp_path / "drive.mcap"
    out.write_bytes(b"a drive")
    with pytest.raises(UserError, match="exists"):
        _session(tmp_path, "--imu", "/dev/null", "-o", str(out))
    out.unlink()
    out.with_name("drive.mcap.part").write_bytes(b"half a drive")
    with pytest.raises(UserError, match="navhil recover"):
        _session(tmp_path, "--imu", "/dev/null", "-o", str(out))


def test_a_navigator_that_fails_costs_the_fusion_not_the_recording(tmp_path):
    """No real navigator fails on purpose, so this one does: one line in /diagnostics, fusion off,
    every byte still recorded and decoded."""

    class Failing:
        def step(self, frame):
            raise FloatingPointError("singular covariance")

    _, chunks = stream("imu440", 0.0, 1.0)
    with CaptureWriter(tmp_path / "x.mcap", {"devices": {"imu440": {"baud": 115200}}}) as w:
        rec = Recorder(w, {"imu440": 115200}, Failing())
        for k, c in enumerate(chunks):
            rec.raw("imu440", 0.01 * k, c)
            rec.fuse(0.01 * k)
        rec.finish()
        assert rec.fusion_failed.startswith("live fusion stopped at t = 0.000 s: FloatingPointError")
        assert rec.navigator is None
    with Capture(tmp_path / "x.mcap") as c:
        assert b"".join(d for _, d in c.raw("imu440")) == b"".join(chunks)
        assert c.topics()["/imu"][1] == len(chunks)
        assert [m.message for _, m in c.decoded("/diagnostics")] == [rec.fusion_failed]


def test_the_live_navigator_runs_at_the_configured_imu_rate():
    # [imu] rate_hz = 50: the INS integrates 20 ms samples in 40 ms epochs, not 100 Hz periods
    assert (make_navigator("kf").config.imu_rate, make_navigator("kf").config.epoch_samples) == (100.0, 5)
    slow = make_navigator("kf", imu_rate_hz=50.0)
    assert (slow.config.imu_rate, slow.config.epoch_samples) == (50.0, 2)
