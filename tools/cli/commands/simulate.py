"""``navhil simulate SCENARIO -o capture.mcap [--seed N] [--duration S]``: a simulated drive as a capture.
``navhil simulate SCENARIO --live [--speed X] [--start S] [--ports-dir DIR] [--can] [--view [HOST:PORT]]
[--view-allow-remote]``: the drive's devices live.

The scenario (a shipped name such as ``suburban``, or a TOML file) goes through the trajectory, the sensor
error models and the simulated firmware of the three devices (``firmware_sim.streams``). The capture holds
what a logger on the rig would have recorded: one raw message per device write (log time = its first
byte), the vehicle bus's wheel speed on ``/can/raw`` (J1939 CCVS1, ``firmware_sim.odometer``), the
channels the drivers decode from those, and the truth (``/truth/*``) at 10 Hz, with the metadata of what
was simulated. Time 0 is the scenario's start UTC.

With ``--live`` the three devices run in real time (``firmware_sim.live``), each on a pty reached through
a stable symlink ``DIR/imu440``, ``DIR/superstar2``, ``DIR/kvh``: they stream at the rig's configuration
and answer the logger's commands, until SIGINT / SIGTERM / SIGHUP or the drive's end, so ``navhil log``
runs here as on the rig. With ``--can`` the vehicle's CAN bus too, an slcan adapter end at ``DIR/can``
carrying the wheel speed (``navhil log --can slcan:DIR/can@250000``). The devices' processes end with
this one, however it ends.

With ``--view`` the devices' streams are served to Foxglove as they are sent, the same view as ``navhil
log --live`` (``tools.logger.live_feed``, docs/live-view.md): decoded ``/imu``, ``/gps/fix``,
``/compass/heading`` ... with a capture's schemas and a ``/status``, on 127.0.0.1:8765 by default.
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

from firmware_sim.rig import LiveError, LiveSim, check_live, check_ports_dir
from tools.capture.atomic import check_output
from tools.capture.simulated import write_capture
from tools.cli.arguments import SEED, number_arg
from tools.errors import UserError
from tools.logger import live_view
from tools.logger.config import FLAGS

if TYPE_CHECKING:
    from firmware_sim.streams import Drive
    from tools.logger.live_view import LiveView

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
    p.add_argument("--can", action="store_true",
                   help="with --live: the vehicle's CAN bus too (the wheel speed), an slcan end at DIR/can")
    p.add_argument("--view", nargs="?", const=live_view.DEFAULT_ADDRESS, metavar="HOST:PORT",
                   help="with --live: serve the devices' streams to Foxglove over a WebSocket as they are "
                        f"sent (default {live_view.DEFAULT_ADDRESS}; docs/live-view.md)")
    p.add_argument("--view-allow-remote", action="store_true",
                   help="let --view serve beyond this machine (the view has no access control)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.live == (args.output is not None):
        raise UserError("give either -o FILE.mcap (a capture) or --live (devices on ports)")
    if args.output is not None:
        check_output(args.output, what="capture")
    if args.can and not args.live:
        raise UserError("--can goes with --live (a capture always has the vehicle bus on /can/raw)")
    if args.view is not None and not args.live:
        raise UserError("--view goes with --live (it serves the live devices' streams)")
    if args.view_allow_remote and args.view is None:
        raise UserError("--view-allow-remote needs --view")
    address = None
    if args.view is not None:
        address = live_view.check_address(args.view, args.view_allow_remote, "--view", "--view-allow-remote")
    try:
        if args.live and args.ports_dir is not None:
            check_ports_dir(args.ports_dir)
        # binding the port is the check that it is free, before the drive is computed
        view = live_view.LiveView(*address, name="navhil simulate", flag="--view") if address else None
        try:
            return _simulate(args, view)
        finally:
            if view is not None:
                view.close()
    except LiveError as e:
        raise UserError(str(e)) from None


def _simulate(args: argparse.Namespace, view: LiveView | None = None) -> int:
    # Imported here: the simulation's models (scipy) would slow the start-up of every navhil command.
    from firmware_sim.segments import ScenarioError
    from firmware_sim.streams import drive

    try:
        d = drive(args.scenario, seed=args.seed, duration=args.duration)
    except (ScenarioError, ValueError) as e:
        raise UserError(str(e)) from None
    if args.live:
        return run_live(d, args.speed, args.start, args.ports_dir, args.can, view)
    path = write_capture(d, args.output, progress=not args.no_progress)
    print(f"wrote {path}: {d.metadata['source']}, {d.metadata['duration']:.0f} s, "
          + ", ".join(f"{n} {len(s)} writes" for n, s in d.streams.items()), file=sys.stderr)
    return 0


def run_live(d: Drive, speed: float, start: float, ports_dir: Path | None, can: bool = False,
             view: LiveView | None = None) -> int:
    """``navhil simulate --live``: the ports are printed, then the devices (and with ``can`` the vehicle
    bus) run until SIGINT / SIGTERM / SIGHUP or the drive's end; ``view`` serves what they send."""
    from firmware_sim.rig import CAN, CAN_BITRATE
    from tools.logger.live_feed import Feed

    seconds = check_live(d, speed, start)
    made = ports_dir is None
    folder = Path(tempfile.mkdtemp(prefix="navhil-sim-")) if made else ports_dir
    feed = Feed(view, {n: int(info["baud"]) for n, info in d.devices.items()}, can) if view else None
    try:
        with LiveSim(folder, tuple(d.devices), can=can) as sim:
            print(f"simulate: {d.metadata['source']} live at {speed:g}x from {start:g} s "
                  f"({seconds:.0f} s of drive); ports:")
            for name, path in sim.paths.items():
                if name == CAN:
                    print(f"  {name:<11} {path}  (slcan, {CAN_BITRATE} bit/s, {sim.tty(name)})")
                else:
                    print(f"  {name:<11} {path}  ({d.devices[name]['baud']} baud, {sim.tty(name)})")
            bus = f" --can slcan:{sim.paths[CAN]}@{CAN_BITRATE}" if CAN in sim.paths else ""
            print("log it with: navhil log " + " ".join(f"--{FLAGS[n]} {p}" for n, p in sim.paths.items()
                                                       if n != CAN) + bus + " -o drive.mcap", flush=True)
            if feed is not None and view is not None:
                print(f"simulate: live view on {view.url} (Foxglove: open connection, Foxglove WebSocket; "
                      "layout docs/foxglove-layout.json)", flush=True)
                feed.start()
            stop = threading.Event()
            for sig in STOP_SIGNALS:
                if sig == signal.SIGHUP and signal.getsignal(sig) == signal.SIG_IGN:
                    continue  # under nohup: meant to outlive the terminal
                signal.signal(sig, lambda *_: stop.set())
            sim.run(d, speed, start, on_sent=feed.sent if feed is not None else None)
            while sim.running and not stop.wait(0.1):
                pass
            print("simulate: stopped" if stop.is_set() else "simulate: the drive has ended", flush=True)
    finally:
        if feed is not None:
            feed.close()
            if feed.error:
                print(f"simulate: the live view met an error and went on: {feed.error}", file=sys.stderr)
        if made:
            os.rmdir(folder)
    return 0
