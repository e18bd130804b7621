"""``navhil log`` as a subprocess, the way ``navhil demo`` runs the
logger: as users run it, on serial ports and optionally an slcan adapter, its stderr into a file, stopped
with SIGINT so that it finishes its capture. It gets SIGTERM (and finishes its capture) when the process
that started it dies, however it dies (a parent-death signal)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO

from hil.vserial import open_paths, parent_death_signal
from tools.capture import drive
from tools.capture.atomic import PART_SUFFIX, part_path
from tools.errors import UserError
from tools.logger.config import FLAGS

LOGGER = [sys.executable, "-m", "tools.cli", "log"]
OPEN_TIMEOUT = 30.0  # s the logger may take to start and open its ports (imports, a busy machine)
RECORDING_SETTLE = 0.3  # s after the logger's capture appears before it is sent anything
STOP_TIMEOUT = 30.0  # s the logger may take to finish its capture after SIGINT
CAN_BITRATE = 500_000  # bit/s of a CAN bus nothing else gives a rate for (a capture without one)


class Logger:
    """``navhil log`` as a subprocess on serial ports (device -> path) and optionally an slcan adapter
    (``can``: its pty path, at ``bitrate``), writing ``output``; its stderr goes to ``stderr`` (a file: a
    pipe nobody reads would stall it). ``wait_open`` waits until it holds every port; ``stop`` sends
    SIGINT and waits for the capture to be finished. It gets SIGTERM (and finishes its capture) when
    this process dies."""

    def __init__(self, ports: Mapping[str, str | Path], bauds: Mapping[str, int], output: Path,
                 extra: Sequence[str], stderr: IO[str], can: str | None = None,
                 bitrate: int = CAN_BITRATE) -> None:
        self.output = output
        self.split = any(a in ("--split-size", "--split-duration") for a in extra)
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
        it the start-up work that holds its interpreter just after it opened the ports, when its first
        reads come late (docs/architecture.md#real-time-budget)."""
        self.wait_open(timeout)
        self._wait(self._capture_open, timeout, "open its capture")
        time.sleep(RECORDING_SETTLE)

    def _capture_open(self) -> bool:
        """Whether the capture (a split run: its first part) is there, as a ``.part`` being written."""
        if not self.split:
            return self.part.exists()
        return any(drive.part_pattern(self.output).fullmatch(p.name[:-len(PART_SUFFIX)])
                   for p in self.output.parent.glob(f"*{PART_SUFFIX}"))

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
