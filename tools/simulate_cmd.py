"""``navhil simulate SCENARIO -o capture.mcap [--seed N] [--duration S]``: a simulated drive as a capture.
``navhil simulate SCENARIO --live [--speed X] [--start S] [--ports-dir DIR]``: the drive's devices live.

The scenario (a shipped name such as ``suburban``, or a TOML file) goes through the trajectory, the sensor
error models and the simulated firmware of the three devices (``firmware_sim.streams``). The capture holds
what a logger on the rig would have recorded: one raw message per device write (log time = its first
byte), the channels the drivers decode from those bytes, and the truth (``/truth/*``) at 10 Hz, with the
metadata of what was simulated. Time 0 is the scenario's start UTC.

With ``--live`` the three devices run in real time (``firmware_sim.live``), each on a pty reached through
a stable symlink ``DIR/imu440``, ``DIR/superstar2``, ``DIR/kvh``: they stream at the rig's configuration
and answer the logger's commands, until SIGINT / SIGTERM / SIGHUP or the drive's end, so ``navhil log``
runs here as on the rig. The devices' processes end with this one, however it ends.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import tempfile
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from hil.vserial import PtyPair
from tools.arguments import SEED, number_arg
from tools.capture.atomic import check_output
from tools.capture.simulated import write_capture
from tools.errors import UserError
from tools.log_config import SENSORS

if TYPE_CHECKING:
    from firmware_sim.devices import Schedule, SimDevice
    from firmware_sim.live import LiveRig
    from firmware_sim.streams import Drive

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="a simulated drive (scenario) as a capture: raw, decoded and truth")
    p.add_argument("scenario", help="a shipped scenario (suburban, urban-ring) or a scenario TOML file")
    p.add_argument("-o", "--output", help="the capture (.mcap) to write")
    p.add_argument("--seed", type=SEED, default=0, help="which simulated units (sensor errors; default 0)")
    p.add_argument("--duration", type=number_arg(), default=None,
                   help="only the first S seconds of the drive")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--live", action="store_true",
                   help="run the devices live on pty ports (until SIGINT or the drive's end), no capture")
    p.add_argument("--speed", type=number_arg(), default=1.0,
                   help="with --live: simulation speed (default 1)")
    p.add_argument("--start", type=number_arg(above=-math.inf), default=0.0,
                   help="with --live: begin S s into the drive (the rig was powered up S s before)")
    p.add_argument("--ports-dir", type=Path,
                   help="with --live: where the port symlinks go (default: a new temporary directory)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.live == (args.output is not None):
        raise UserError("give either -o FILE.mcap (a capture) or --live (devices on ports)")
    if args.output is not None:
        check_output(args.output, what="capture")
    if args.live and args.ports_dir is not None:
        _check_ports_dir(args.ports_dir)
    # Imported here: the simulation's models (scipy) would slow the start-up of every navhil command.
    from firmware_sim.segments import ScenarioError
    from firmware_sim.streams import drive

    try:
        d = drive(args.scenario, seed=args.seed, duration=args.duration)
    except (ScenarioError, ValueError) as e:
        raise UserError(str(e)) from None
    if args.live:
        return run_live(d, args.speed, args.start, args.ports_dir)
    path = write_capture(d, args.output, progress=not args.no_progress)
    print(f"wrote {path}: {d.metadata['source']}, {d.metadata['duration']:.0f} s, "
          + ", ".join(f"{n} {len(s)} writes" for n, s in d.streams.items()), file=sys.stderr)
    return 0


def _check_ports_dir(folder: Path) -> None:
    if folder.exists() and not folder.is_dir():
        raise UserError(f"--ports-dir {folder} is not a directory")


RIG = ("imu440", "superstar2", "kvh")  # the devices of a simulated rig (drivers.registry names)


def check_live(d: Drive, speed: float, start: float) -> float:
    """The seconds of drive ``d`` left from ``start`` (s); UserError when ``start`` is outside the drive
    or a device's line cannot carry its stream at ``speed``."""
    end = float(d.truth["t"][-1])
    if not speed > 0:
        raise UserError("--speed must be positive")
    if not 0 <= start < end:
        raise UserError(f"--start must be within the drive (0 to {end:.0f} s)")
    for name, use in d.metadata["line"].items():
        if use["worst"] * speed > 1:
            raise UserError(f"at --speed {speed:g} {name}'s packets need {use['worst'] * speed:.0%} of "
                            f"its {d.devices[name]['baud']} baud line")
    return end - start


class LiveSim:
    """A pty port per device, reached through a symlink ``ports_dir/<device>``, made at once so that a
    logger can open them before the devices run; ``run`` starts a drive's devices on them, ``close``
    stops them and removes the links. A context manager."""

    def __init__(self, ports_dir: Path, names: tuple[str, ...] = RIG) -> None:
        self.rig: LiveRig | None = None
        self._ptys: dict[str, PtyPair] = {}
        self.paths: dict[str, Path] = {}
        try:
            _check_ports_dir(ports_dir)
            try:
                ports_dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise UserError(f"cannot make --ports-dir {ports_dir}: {e.strerror}") from None
            for name in names:
                self._ptys[name] = PtyPair()
                self.paths[name] = _link(ports_dir / name, self._ptys[name].path)
        except BaseException:
            self.close()
            raise

    def tty(self, name: str) -> str:
        """The pty slave that ``paths[name]`` points to."""
        return self._ptys[name].path

    def run(self, d: Drive, speed: float = 1.0, start: float = 0.0, lead: float = 0.1) -> LiveRig:
        """Start ``d``'s devices (a forked process each), simulation time 0 = ``start`` s into the drive,
        ``lead`` s from now, until the drive's end."""
        from firmware_sim import live

        seconds = check_live(d, speed, start)
        devices = {name: _From(dev, start) for name, dev in d.rig().items()}
        targets = {name: pty.master for name, pty in self._ptys.items()}
        self.rig = live.start(devices, targets, speed, until=seconds, lead=lead)
        return self.rig

    def close(self) -> None:
        if self.rig is not None:
            self.rig.stop()
        for name, path in self.paths.items():
            if path.is_symlink() and os.readlink(path) == self._ptys[name].path:
                path.unlink()
        for pty in self._ptys.values():
            pty.close()

    def __enter__(self) -> LiveSim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _link(path: Path, target: str) -> Path:
    """``path`` -> ``target``, replacing an older link there (never a file that is not a link)."""
    if path.exists() and not path.is_symlink():
        raise UserError(f"{path} exists and is not a symlink: give another --ports-dir")
    tmp = path.with_name(path.name + ".new")
    try:
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(target)
        os.replace(tmp, path)
    except OSError as e:
        raise UserError(f"cannot make the port link {path}: {e.strerror}") from None
    return path


class _From:
    """A simulated device whose clock starts ``offset`` s into its drive: simulation time t is the
    device's t + offset (``firmware_sim.live.serve`` runs every device from its time 0)."""

    def __init__(self, device: SimDevice, offset: float) -> None:
        self.device, self.offset = device, offset

    @property
    def baud(self) -> int:
        return self.device.baud

    def output(self, t0: float, t1: float) -> Schedule:
        return [(t - self.offset, data) for t, data in self.device.output(t0 + self.offset, t1 + self.offset)]

    def handle(self, data: bytes, t: float) -> bytes:
        return self.device.handle(data, t + self.offset)

    def line_busy(self, t: float, data: bytes) -> None:
        self.device.line_busy(t + self.offset, data)


def run_live(d: Drive, speed: float, start: float, ports_dir: Path | None) -> int:
    """``navhil simulate --live``: the ports are printed, then the devices run until SIGINT / SIGTERM /
    SIGHUP or the drive's end."""
    seconds = check_live(d, speed, start)
    made = ports_dir is None
    folder = Path(tempfile.mkdtemp(prefix="navhil-sim-")) if made else ports_dir
    try:
        with LiveSim(folder, tuple(d.devices)) as sim:
            print(f"simulate: {d.metadata['source']} live at {speed:g}x from {start:g} s "
                  f"({seconds:.0f} s of drive); ports:")
            for name, path in sim.paths.items():
                print(f"  {name:<11} {path}  ({d.devices[name]['baud']} baud, {sim.tty(name)})")
            flags = {device: flag for flag, (device, _) in SENSORS.items()}
            print("log it with: navhil log " + " ".join(f"--{flags[n]} {p}" for n, p in sim.paths.items())
                  + " -o drive.mcap", flush=True)
            stop = threading.Event()
            for sig in STOP_SIGNALS:
                if sig == signal.SIGHUP and signal.getsignal(sig) == signal.SIG_IGN:
                    continue  # under nohup: meant to outlive the terminal
                signal.signal(sig, lambda *_: stop.set())
            rig = sim.run(d, speed, start)
            while rig.running and not stop.wait(0.1):
                pass
            print("simulate: stopped" if stop.is_set() else "simulate: the drive has ended", flush=True)
    finally:
        if made:
            os.rmdir(folder)
    return 0
