"""``navhil log``: the onboard logger. Sets up the rig's devices, records every byte each port delivers and
the decoded frames into one capture (MCAP), fuses them live, and sends the solution on CAN.

    navhil log --imu PORT --gps PORT --compass PORT [--can BUS] [--can-out BUS] -o drive.mcap
               [--config FILE.toml] [--duration S] [--method kf|none] [--no-setup]
               [--split-size MB] [--split-duration S] [--keep-free GB]
               [--status-every S] [--status-file PATH]
               [--live [HOST:PORT]] [--live-allow-remote]

Each device is pinged and configured (IMU-440: S1 at 100 Hz; Superstar II: #20 at 1 Hz; KVH: NMEA HDM
at 10 Hz), its baud searched when the configured one gets no answer. A status line goes to stderr once
a second. SIGINT, SIGTERM or SIGHUP (the SSH session it ran in was lost) finishes the file
(``drive.mcap.part`` renamed to ``drive.mcap``); a port that goes away is reopened when it returns; a
full disk stops the logger with one line, the ``.part`` file complete up to the last flush (``navhil
recover``). ``--live`` serves the recording to Foxglove as it is written (docs/live-view.md).

With ``--split-size`` / ``--split-duration`` the drive is written as parts
``drive-YYYYmmddTHHMMSS-NNN.mcap``, each a whole capture, and ``--keep-free`` deletes the oldest of this
output's complete parts before the disk falls below it (docs/logger.md). ``--status-every`` spaces the
status lines (60 under systemd: one a minute in the journal); ``--status-file`` rewrites a file each
second with the status as one JSON line.

The options and the output are checked before any port is opened. A ``drive.mcap.part`` left by a
logger stopped before it recorded anything (empty, or an MCAP without a message: nothing ``navhil
recover`` could save) is removed with one line; one that holds messages is refused.
"""

from __future__ import annotations

import argparse
import faulthandler
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from drivers import registry
from tools import __version__
from tools.capture import drive
from tools.capture.atomic import PART_SUFFIX, check_output, is_locked, part_path
from tools.capture.recover import holds_no_message
from tools.cli.arguments import number_arg
from tools.errors import UserError
from tools.logger import config as log_config
from tools.logger import live_view
from tools.logger.parts import GB, MB, Split, check_keep_free
from tools.logger.recorder import STATUS_EVERY, PortSpec, Session, make_navigator, record

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("log", help="record the rig live into a capture (setup, raw + decoded, fusion)")
    for name, device in log_config.SENSORS.items():
        p.add_argument(f"--{name}", metavar="PORT", help=f"{registry.get(device).description}: serial port")
        p.add_argument(f"--{name}-baud", metavar="BAUD", type=number_arg(int),
                       help=f"its line rate (default {registry.get(device).baud})")
    p.add_argument("--can", metavar="BUS", help="CAN bus to record, e.g. slcan:/dev/ttyACM0@500000")
    p.add_argument("--can-out", metavar="BUS", help="CAN bus for the J1939 output (IMU samples, solution)")
    p.add_argument("-o", "--output", type=Path, help="the capture to write (.mcap)")
    p.add_argument("--config", type=Path, help="TOML configuration (see tools/logger/config.py)")
    p.add_argument("--duration", type=number_arg(),
                   help="stop after this many seconds (default: at SIGINT)")
    p.add_argument("--method", help="live fusion method: none, kf, kf-nhc, ... (navhil evaluate --methods "
                                    "list; default kf)")
    p.add_argument("--no-setup", action="store_true", help="record the devices as they are: no commands")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.add_argument("--live", nargs="?", const=live_view.DEFAULT_ADDRESS, metavar="HOST:PORT",
                   help="serve the recording live to Foxglove over a WebSocket (default "
                        f"{live_view.DEFAULT_ADDRESS}; docs/live-view.md)")
    p.add_argument("--live-allow-remote", action="store_true",
                   help="let --live serve beyond this machine (the view has no access control)")
    p.add_argument("--split-size", metavar="MB", type=number_arg(),
                   help="start a new part NAME-YYYYmmddTHHMMSS-NNN.mcap once a part holds this many MB")
    p.add_argument("--split-duration", metavar="S", type=number_arg(),
                   help="start a new part once a part spans this many seconds (with --split-size: "
                        "whichever comes first)")
    p.add_argument("--keep-free", metavar="GB", type=number_arg(),
                   help="delete the oldest complete parts of this output (NAME-*-NNN.mcap) before the "
                        "disk's free space falls below this many GB")
    p.add_argument("--status-every", metavar="S", type=number_arg(),
                   help="seconds between status lines (default 1; 60 for one line a minute in a journal)")
    p.add_argument("--status-file", metavar="PATH", type=Path,
                   help="rewrite PATH each second, atomically, with the status as one JSON line")
    p.set_defaults(run=run)


def _pick(arg: Any, cfg: dict[str, Any], key: str, default: Any = None) -> Any:
    return arg if arg is not None else cfg.get(key, default)


def session_from(args: argparse.Namespace, cfg: dict[str, Any]) -> tuple[Session, str]:
    """The session the options and the configuration file describe (options win), and its method."""
    devices = {}
    setup = not args.no_setup and cfg.get("setup", True)
    for name, device in log_config.SENSORS.items():
        table = cfg.get(name, {})
        url = _pick(getattr(args, name.replace("-", "_")), table, "port")
        if url is None:
            continue
        dev = registry.get(device)
        if setup:
            _ = dev.plan  # a device without a set-up plan: one line, before any port is opened
        # the command line's numbers are checked by argparse, the file's by log_config.load
        baud = _pick(getattr(args, f"{name.replace('-', '_')}_baud"), table, "baud", dev.baud)
        spec = PortSpec(url, baud, float(table.get("rate_hz", dev.rate_hz or 1.0)))
        try:
            dev.check_rate(spec.rate_hz)
        except ValueError as e:
            raise UserError(f"[{name}] rate_hz: {e}") from None
        devices[device] = spec
    can = cfg.get("can", {})
    bus, bus_out = _pick(args.can, can, "bus"), _pick(args.can_out, can, "out")
    if not devices and bus is None:
        flags = ", ".join(f"--{n}" for n in log_config.SENSORS)
        raise UserError(f"nothing to log: give {flags} or --can (or their tables in --config)")
    output = _pick(args.output, cfg, "output")
    if output is None:
        raise UserError("no output: give -o FILE.mcap (or output = ... in --config)")
    method = _pick(args.method, cfg, "method", "kf")
    duration = _pick(args.duration, cfg, "duration")
    split = Split(_megabytes(_pick(args.split_size, cfg, "split_size")),
                  _pick(args.split_duration, cfg, "split_duration"))
    keep_free_gb = _pick(args.keep_free, cfg, "keep_free")
    _check_output(Path(output), split.on)
    keep_free = None
    if keep_free_gb is not None:
        check_keep_free(Path(output).parent, keep_free_gb)
        keep_free = round(keep_free_gb * GB)
    fusion = {"method": method, "mounting": cfg.get("mounting"),
              "declination_deg": cfg.get("declination_deg", 0.0)}
    meta = {"fusion": fusion, "software": f"navhil {__version__}",
            "config": str(args.config) if args.config else None}
    status_every = _pick(args.status_every, cfg, "status_every", STATUS_EVERY)
    status_file = _pick(args.status_file, cfg, "status_file")
    if status_file is not None:
        status_file = Path(status_file)
        check_output(status_file, [output], what="status file")
        if (status_file.exists() or status_file.is_symlink()) and (status_file.is_symlink()
                                                                   or not status_file.is_file()):
            # it is replaced by a rename each second: never over a device, a pipe or a link's target
            raise UserError(f"status file {status_file} exists and is not a regular file: give another path")
    return Session(Path(output), devices, bus, bus_out, duration, setup, None, meta, split=split,
                   keep_free=keep_free, status_every=status_every, status_file=status_file), method


def _megabytes(mb: float | None) -> int | None:
    if mb is None:
        return None
    size = mb * MB
    if size < 1:
        raise UserError(f"--split-size {mb:g} MB is less than one byte")
    return round(min(size, 2.0**62))  # larger than any disk: never reached


def _check_output(path: Path, split: bool = False) -> None:
    """Refuse, before any device is touched, an output that would overwrite a drive or cannot be made;
    remove a ``.part`` that an earlier logger left with nothing in it. A split run writes new parts
    beside ``path`` (each made new): only its folder is checked."""
    check_output(path, what="capture")
    if split:
        _note_interrupted_parts(path)
        return
    part = part_path(path)
    if path.exists():
        raise UserError(f"{path} exists: give another name or remove it")
    if not (part.exists() or part.is_symlink()):
        return
    if is_locked(part):
        raise UserError(f"{part} is being written by another logger: give another name")
    if part.is_file() and not part.is_symlink() and holds_no_message(part):
        part.unlink()
        print(f"navhil log: removed {part}: left by a logger stopped before it recorded anything",
              file=sys.stderr, flush=True)
        return
    raise UserError(f"{part} is left from an interrupted run: complete it (navhil recover) or remove it")


def _note_interrupted_parts(path: Path) -> None:
    """A split run writes new names, so a part an earlier run left unfinished (killed, power lost) does
    not stand in its way: it is only named, for ``navhil recover``."""
    pattern = drive.part_pattern(path)
    try:
        left = sorted(p for p in path.parent.iterdir()
                      if p.name.endswith(PART_SUFFIX) and pattern.fullmatch(p.name[:-len(PART_SUFFIX)])
                      and not is_locked(p))
    except OSError:
        return
    for p in left:
        print(f"navhil log: {p} is left from an interrupted run: complete it with navhil recover {p} -o "
              f"{p.name[:-len(PART_SUFFIX)]}", file=sys.stderr, flush=True)


class _Console:
    """Status lines rewrite one line on a terminal; elsewhere each is a line of its own."""

    def __init__(self, quiet: bool) -> None:
        self.tty = sys.stderr.isatty()
        self.quiet = quiet
        self._open = False
        self._lost = False  # stderr failed

    def report(self, text: str) -> None:
        self.end()
        self._print(f"navhil log: {text}")

    def status(self, text: str) -> None:
        if self.quiet:
            return
        if self.tty:
            self._print(f"\r\x1b[K{text}", end="")
            self._open = True
        else:
            self._print(text)

    def end(self) -> None:
        if self._open:
            self._print("")
            self._open = False

    def _print(self, text: str, end: str = "\n") -> None:
        """A line on stderr. Once stderr fails (the terminal went with a lost SSH session: EIO) the
        logger goes on silent: its console must never cost the recording."""
        if self._lost:
            return
        try:
            print(text, end=end, file=sys.stderr, flush=True)
        except OSError:
            self._lost = True


def run(args: argparse.Namespace) -> int:
    cfg = log_config.load(args.config) if args.config else {}
    session, method = session_from(args, cfg)
    address = log_config.live_address(args.live, args.live_allow_remote, cfg, args.config)
    fusion = session.metadata["fusion"]
    imu = session.devices.get("imu440")
    session.navigator = make_navigator(method, fusion["mounting"], fusion["declination_deg"],
                                       imu.rate_hz if imu is not None else None)
    if address is not None:  # binding the port is the check that it is free, before any device is opened
        session.live = live_view.LiveView(*address)
    stop = threading.Event()
    for sig in STOP_SIGNALS:
        if sig == signal.SIGHUP and signal.getsignal(sig) == signal.SIG_IGN:
            continue  # started under nohup: the user wants it to outlive the terminal
        signal.signal(sig, lambda *_: stop.set())
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # SIGUSR1: every thread's stack to stderr
    console = _Console(args.quiet)
    if session.live is not None:
        console.report(f"live view on {session.live.url} (Foxglove: open connection, Foxglove WebSocket; "
                       "layout docs/foxglove-layout.json)")
    try:
        path = record(session, stop, console.report, console.status)
    finally:
        console.end()
        if session.live is not None:
            session.live.close()
    console.report(f"wrote {path}")
    return 0
