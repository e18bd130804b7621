"""``navhil hil-test CAPTURE [--json] [--speed X] [--duration S]``: replay a capture into the real logger and
check what it recorded.

The capture's raw serial channels (``Capture.raw``, at the bauds in its metadata) are replayed with their
timing by ``hil.replay`` in a process of its own onto one pty per device, and its CAN channel (``/can/raw``)
onto an slcan adapter end of ``hil.canlink.SlcanHub``; ``navhil log --no-setup --method none`` runs as a
subprocess on the pty paths and the hub's other end (a replay cannot answer the logger's commands, so it
records the devices as they are), writes a temporary capture and is stopped with SIGINT. ``hil.timing``
then decodes both sides and compares them per device: frames sent, received, lost, duplicated and altered
(all three must be 0), and the arrival-time error of each frame's first byte against the schedule
(|logger's stamp - scheduled time|, us: p50, p99, max). Exit 1 when anything was lost, duplicated or
altered, or when a device's replayed bytes hold no frame at all (nothing was tested): each device's
``problems`` in the JSON, a note on its line of the table. CAN frames are compared by content; their
error is the logger's receive time (it stamps a frame when python-can returns it) against the scheduled
one.

The logger and the replay run as children that end when this process does, even by SIGKILL (a parent-
death signal); SIGTERM, SIGHUP and SIGINT stop them, remove the temporary folder (``navhil-hil-*``) and
exit 130.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from drivers import registry
from hil.vserial import open_paths, parent_death_signal
from tools.arguments import number_arg
from tools.capture.atomic import part_path
from tools.errors import UserError
from tools.log_config import SENSORS

LOGGER = [sys.executable, "-m", "tools.cli", "log"]
FLAGS = {device: flag for flag, (device, _) in SENSORS.items()}  # imu440 -> imu (--imu, --imu-baud)
OPEN_TIMEOUT = 30.0  # s the logger may take to start and open its ports (imports, a busy machine)
RECORDING_SETTLE = 0.3  # s after the logger's capture appears before it is sent anything
SETTLE = 0.5  # s after the replay's last byte before the logger is stopped: it has read everything
STOP_TIMEOUT = 30.0  # s the logger may take to finish its capture after SIGINT
BAD = ("lost", "duplicated", "altered")
CAN_BITRATE = 500_000  # bit/s of the replayed bus when the capture's metadata does not say


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hil-test", help="replay a capture into the real logger over ptys and compare")
    p.add_argument("capture", type=Path, help="the capture (.mcap) whose raw channels are replayed")
    p.add_argument("--json", action="store_true", help='print {"devices": {...}} as JSON, not a table')
    p.add_argument("--speed", type=number_arg(), default=1.0, help="replay speed factor (default 1)")
    p.add_argument("--duration", type=number_arg(), help="replay only the first S seconds of the capture")
    p.set_defaults(run=run)


class Logger:
    """``navhil log`` as a subprocess on serial ports (device -> path) and optionally an slcan adapter
    (``can``: its pty path, at ``bitrate``), writing ``output``; its stderr goes to ``stderr`` (a file: a
    pipe nobody reads would stall it). ``wait_open`` waits until it holds every port; ``stop`` sends
    SIGINT and waits for the capture to be finished. It gets SIGTERM (and finishes its capture) when
    this process dies."""

    def __init__(self, ports: Mapping[str, str | Path], bauds: Mapping[str, int], output: Path,
                 extra: Sequence[str], stderr: IO[str], can: str | None = None,
                 bitrate: int = CAN_BITRATE) -> None:
        args = [a for d, path in ports.items()
                for a in (f"--{FLAGS[d]}", str(path), f"--{FLAGS[d]}-baud", str(bauds[d]))]
        if can is not None:
            args += ["--can", f"slcan:{can}@{bitrate}"]
        self.ports = [os.path.realpath(p) for p in [*ports.values(), *([can] if can else [])]]
        self.part = part_path(output)
        self.stderr = stderr
        self.proc = subprocess.Popen([*LOGGER, *args, "-o", str(output), *extra], stdout=subprocess.DEVNULL,
                                     stderr=stderr, stdin=subprocess.DEVNULL,
                                     preexec_fn=parent_death_signal(signal.SIGTERM))

    def wait_open(self, timeout: float = OPEN_TIMEOUT) -> None:
        """Until the logger holds every port open (pyserial flushes a port's input when it opens it: bytes
        sent before that are lost); UserError if it ends or takes longer than ``timeout`` s."""
        self._wait(lambda: set(self.ports) <= open_paths(self.proc.pid), timeout, "open its ports")

    def wait_recording(self, timeout: float = OPEN_TIMEOUT) -> None:
        """Until the logger has its ports open and its capture (``.part``) too: set-up is over, and with
        it the start-up work that holds its interpreter (the first ~0.2 s after opening the ports, where
        reads were measured up to 0.13 s late)."""
        self.wait_open(timeout)
        self._wait(self.part.exists, timeout, "open its capture")
        time.sleep(RECORDING_SETTLE)

    def _wait(self, ready: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise UserError(f"the logger ended (exit {self.proc.returncode}) before it could {what}")
            if ready():
                return
            time.sleep(0.02)
        self.kill()
        raise UserError(f"the logger did not {what} in {timeout:g} s")

    def stop(self, timeout: float = STOP_TIMEOUT) -> int:
        """SIGINT, then its exit code once it has finished its capture."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGUSR1)  # the logger dumps its threads' stacks into its stderr
            time.sleep(1.0)
            self.kill()
            dump = Path(tempfile.gettempdir()) / f"navhil-hil-logger-{self.proc.pid}.txt"
            self.stderr.flush()
            shutil.copyfile(self.stderr.name, dump)
            raise UserError(f"the logger did not finish its capture in {timeout:g} s after SIGINT "
                            f"(its threads' stacks: {dump})") from None

    def kill(self, grace: float = 0.0) -> None:
        """End the logger if it still runs: SIGTERM and up to ``grace`` s to finish its capture (when
        ``grace`` is given), then SIGKILL."""
        if self.proc.poll() is not None:
            return
        if grace > 0:
            self.proc.terminate()
            try:
                self.proc.wait(grace)
                return
            except subprocess.TimeoutExpired:
                pass
        self.proc.kill()
        self.proc.wait()


Schedules = dict[str, list[tuple[float, Any]]]


def schedules(capture: Path, duration: float | None = None, damage: list | None = None
              ) -> tuple[Schedules, dict[str, int]]:
    """The capture's raw channels as replay schedules (the first ``duration`` s of the capture when
    given): ``(t s, bytes)`` per serial device and ``(t s, can.Message)`` for ``can``; and the line rate
    of each (baud; bit/s for CAN)."""
    from tools.capture import CAN_DEVICE
    from tools.capture.codecs import can_message
    from tools.capture.reader import Capture

    out: dict[str, list[tuple[float, Any]]] = {}
    with Capture(capture) as c:
        for device in c.raw_devices():
            if device == CAN_DEVICE:
                out[device] = [(t, can_message(t, data)) for t, data in c.raw(device)]
            elif device in FLAGS:
                out[device] = [(t, data) for t, data in c.raw(device) if data]
        rates = {d: int(c.devices.get(d, {}).get("baud") or registry.get(d).baud) for d in out if d in FLAGS}
        if CAN_DEVICE in out:
            _, _, bitrate = str(c.devices.get(CAN_DEVICE, {}).get("bus", "")).partition("@")
            rates[CAN_DEVICE] = int(bitrate) if bitrate.isdigit() else CAN_BITRATE
        if damage is not None:
            damage.extend(c.damage())  # skipped, and told on stderr: the replay plays what verified
    out = {d: s for d, s in out.items() if s}
    if not out:
        raise UserError(f"{capture} has no raw channel to replay")
    if duration is not None:
        first = min(s[0][0] for s in out.values())
        out = {d: [(t, b) for t, b in s if t < first + duration] for d, s in out.items()}
    return out, rates


def replay_into_logger(plan: Mapping[str, Sequence[tuple[float, Any]]], rates: Mapping[str, int],
                       speed: float, workdir: Path) -> tuple[Any, dict[str, list[tuple[float, Any]]], str]:
    """Replay ``plan`` (device -> schedule, as ``schedules`` gives) at ``speed`` onto ptys (and an slcan
    hub) read by a ``navhil log`` subprocess; returns the replay's result (``hil.replay.ReplayResult``),
    what the logger recorded per device (its capture's raw channels, ``(t, bytes)`` or ``(t,
    can.Message)`` on the monotonic clock, the replay's) and the logger's stderr."""
    from hil import replay
    from hil.canlink import SlcanHub
    from hil.vserial import PtyPair
    from tools.capture import CAN_DEVICE
    from tools.capture.codecs import can_message
    from tools.capture.reader import Capture

    output = workdir / "replayed.mcap"
    serial = [d for d in plan if d != CAN_DEVICE]
    hub = SlcanHub(2) if CAN_DEVICE in plan else None
    ptys = {d: PtyPair() for d in serial}
    err_path = workdir / "logger.txt"
    try:
        with open(err_path, "w") as err:
            logger = Logger({d: p.path for d, p in ptys.items()}, rates, output,
                            ["--no-setup", "--method", "none", "--quiet"], err,
                            can=hub.paths[0] if hub else None, bitrate=rates.get(CAN_DEVICE, CAN_BITRATE))
            try:
                logger.wait_recording()
                tracks: list[replay.Track] = [replay.SerialTrack(d, ptys[d].master, list(plan[d]), rates[d])
                                              for d in serial]
                if hub is not None:
                    tracks.append(replay.CanTrack(CAN_DEVICE, hub.bus_kwargs(1, rates[CAN_DEVICE]),
                                                  list(plan[CAN_DEVICE])))
                run = replay.start(tracks, speed=speed, lead=0.3)
                with run:
                    result = run.wait(None if run.end is None else run.end - time.monotonic() + 30.0)
                time.sleep(SETTLE)
                rc = logger.stop()
            finally:
                logger.kill()
        text = err_path.read_text()
        if rc != 0:
            last = text.strip().splitlines()[-1] if text.strip() else "no output"
            raise UserError(f"the logger failed (exit {rc}): {last}")
    finally:
        for p in ptys.values():
            p.close()
        if hub is not None:
            hub.close()
    with Capture(output) as c:
        got = {d: list(c.raw(d)) for d in serial}
        if hub is not None:
            got[CAN_DEVICE] = [(t, can_message(t, data)) for t, data in c.raw(CAN_DEVICE)]
    return result, got, text


def compare(result: Any, got: Mapping[str, Sequence[tuple[float, Any]]],
            rates: Mapping[str, int]) -> dict[str, Any]:
    """``hil.timing.compare`` of what the replay sent (planned times) with what the logger recorded."""
    from hil import timing

    return timing.compare({d: result.schedule(d) for d in got}, got, rates)


NO_FRAMES = "no frames sent: its replayed bytes decode to nothing"


def problems(device: Mapping[str, Any]) -> list[str]:
    """What failed for one device of ``compare``'s report: frames lost, duplicated, altered, or none
    sent at all (a channel of bytes no decoder recognises tests nothing)."""
    out = [f"{device[k]} {k}" for k in BAD if device[k]]
    if not device["sent"]:
        out.append(NO_FRAMES)
    return out


def failed(report: Mapping[str, Any]) -> bool:
    """Whether any device lost, duplicated or altered a frame, or sent none."""
    return any(problems(d) for d in report["devices"].values())


def table(report: Mapping[str, Any]) -> str:
    """``hil.timing.table`` with a device's failure beyond its counts (no frames) noted on its line."""
    from hil import timing

    lines = timing.table(report).splitlines()
    for k, d in enumerate(report["devices"].values(), start=1):
        if not d["sent"]:
            lines[k] += f"  FAILED: {NO_FRAMES}"
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from hil import replay

    damage: list[dict[str, Any]] = []
    plan, bauds = schedules(args.capture, args.duration, damage)
    for d, s in plan.items():
        if d not in FLAGS:
            continue  # a CAN bus's load is the slcan hub's to keep
        load = replay.line_load(replay.SerialTrack(d, -1, s, bauds[d]), args.speed)
        if load > 1:
            raise UserError(f"at --speed {args.speed:g} {d} needs {load:.0%} of its {bauds[d]} baud line")
    with tempfile.TemporaryDirectory(prefix="navhil-hil-") as tmp:
        result, got, _ = replay_into_logger(plan, bauds, args.speed, Path(tmp))
    report = compare(result, got, bauds)
    if damage:  # only then: the report's keys are a contract ({"devices"})
        report["damage"] = damage
    for d in report["devices"].values():
        d["problems"] = problems(d)
    if args.json:
        print(json.dumps(report))
    else:
        span = max(s[-1][0] for s in plan.values()) - min(s[0][0] for s in plan.values())
        print(f"hil-test: {args.capture} ({span:.1f} s) replayed at {args.speed:g}x into navhil log")
        print(table(report))
        bad = [f"{name}: {', '.join(d['problems'])}" for name, d in report["devices"].items()
               if d["problems"]]
        print("hil-test: FAILED: " + "; ".join(bad) if bad else "hil-test: OK")
    return 1 if failed(report) else 0
