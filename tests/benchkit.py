"""What the bench's tests share to set a run up as users run it: small simulated captures of the serial
devices, ``navhil replay`` as a real subprocess, the foreign unit (tests/foreign_unit.py) on its ports,
and a reader draining pty masters the test holds."""

from __future__ import annotations

import dataclasses
import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from drivers import superstar2
from drivers.frames import GpsFrame
from drivers.superstar2.messages import OP_MODE_NAVIGATION
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from tools.capture.reader import Capture
from tools.capture.simulated import write_capture

ROOT = Path(__file__).resolve().parent.parent
FOREIGN = ROOT / "tests" / "foreign_unit.py"
START = {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0}
PORTS = ("imu440", "superstar2", "kvh", "out-can")


def scenario(standstill: float, speed: float | None = None, cruise: float = 0.0) -> Any:
    """A drive from rest: ``standstill`` s, then (with ``speed``) up to it and ``cruise`` s on."""
    segments: list[dict[str, Any]] = [{"kind": "standstill", "duration": standstill}]
    if speed is not None:
        segments += [{"kind": "accelerate", "speed": speed}, {"kind": "cruise", "duration": cruise}]
    return scenario_from_dict({"start": START, "segments": segments})


def with_fix(data: bytes) -> bytes:
    """A #20 epoch as the receiver sends it with a 3-D fix (the simulated one has none before its time to
    first fix, 45 s in): so that a GPS outage has fixes to take away."""
    frames = superstar2.Decoder().feed(data, 0.0)
    return b"".join(superstar2.encode(dataclasses.replace(
        f, mode="3d", sats=8, hfom=3.0, vfom=5.0, hdop=1.2, vdop=1.8, vel_enu=(0.0, 0.0, 0.0), speed=0.0,
        extra={k: v for k, v in f.extra.items() if k != "nav_mode"} | {"op_mode": OP_MODE_NAVIGATION}))
        if isinstance(f, GpsFrame) else superstar2.encode(f) for f in frames)


def serial_capture(path: Path, scene: Any, seed: int, duration: float, fixes: bool = False) -> Path:
    """A simulated capture of the three serial devices only (a simulated drive's vehicle bus would ask
    for a CAN unit as well); ``fixes``: every GPS epoch with a fix."""
    d = drive(scene, seed=seed, duration=duration, odometer=None)
    if fixes:
        d.streams["superstar2"] = [(t, with_fix(b)) for t, b in d.streams["superstar2"]]
    return write_capture(d, path)


def replay(args: list[str], stderr: Any = subprocess.PIPE) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tools.cli", "replay", *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=stderr)


def wait_links(ports: Path, proc: subprocess.Popen, names: tuple[str, ...] = PORTS) -> None:
    deadline = time.monotonic() + 60
    while not all((ports / n).is_symlink() for n in names):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the bench never made its ports"
        time.sleep(0.05)


def foreign(ports: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(FOREIGN), str(ports), *extra], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def run_with_foreign(capture: Path, tmp_path: Path, plan: str, *extra: str, unit_args: tuple[str, ...] = (),
                     links: tuple[str, ...] = PORTS) -> tuple[int, dict, str, subprocess.Popen]:
    """``navhil replay CAPTURE --ports-dir tmp/ports --plan (plan) --json -o tmp/result.mcap --junit
    tmp/junit.xml`` with the foreign unit on its ports: (exit code, report, stderr, the unit)."""
    plan_path = tmp_path / "plan.toml"
    plan_path.write_text(plan)
    ports = tmp_path / "ports"
    proc = replay([str(capture), "--ports-dir", str(ports), "--plan", str(plan_path), "--json",
                   "-o", str(tmp_path / "result.mcap"), "--junit", str(tmp_path / "junit.xml"), *extra])
    wait_links(ports, proc, links)
    unit = foreign(ports, *unit_args)
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        if unit.poll() is None:
            unit.send_signal(signal.SIGINT)
        unit.wait(10)
    return proc.returncode, json.loads(out), err, unit


def s1_packets(capture: Path, start: float = 0.0, end: float = 1e9) -> int:
    """The capture's IMU-440 writes (one S1 packet each) between ``start`` and ``end`` s from its start."""
    with Capture(capture) as c:
        raw = list(c.raw("imu440"))
    first = raw[0][0]
    return sum(1 for t, _ in raw if start <= t - first < end)


def drain(proc: subprocess.Popen, masters: Mapping[str, int], timeout: float = 120.0) -> dict[str, bytes]:
    """Read pty masters (name -> fd) until ``proc`` ends: every byte each carried."""
    got = {d: b"" for d in masters}
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        ready, _, _ = select.select(list(masters.values()), [], [], 0.1)
        for d, fd in masters.items():
            if fd in ready:
                got[d] += os.read(fd, 65536)
    for d, fd in masters.items():  # what came just before it ended
        while select.select([fd], [], [], 0)[0]:
            got[d] += os.read(fd, 65536)
    return got
