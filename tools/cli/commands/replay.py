"""``navhil replay CAPTURE [--ports-dir DIR | --imu PORT --gps PORT --compass PORT] [--can BUS]
[--out-can BUS] [--plan PLAN.toml] [--speed X] [--from S] [--to S] [--loop N] [--open-timeout S] [--json]
[--junit FILE] [--png FILE] [-o RESULT.mcap] [--live [HOST:PORT]]``: the HIL bench (``tools.bench``,
docs/bench.md).

The capture's raw channels play onto a unit's ports with their timing and the plan's faults, the
devices answering the unit's commands; the unit's CAN output is recorded beside the stimulus as sent
and checked. With ``--ports-dir`` the port names are printed on stderr and the replay starts once the
unit holds every one; the status line goes to stderr every second. Exit 0 when every check passed, 1
when one failed or the run could not finish (a port nobody opened within ``--open-timeout``, the unit
died, Ctrl-C: the report and ``RESULT.mcap`` are written all the same), 2 for a user error. ``--live``
serves the stimulus to Foxglove as it is sent (``tools.logger.live_feed.ReplayLive``, docs/live-view.md).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

from tools.capture.atomic import check_output
from tools.cli.arguments import number_arg
from tools.errors import UserError

DEFAULT_OPEN_TIMEOUT = 30.0


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="the HIL bench: a capture onto a unit's ports, with faults; "
                                      "its outputs checked")
    p.add_argument("capture", nargs="?", type=Path, help="the capture (.mcap); or the plan's capture")
    p.add_argument("--ports-dir", type=Path,
                   help="make a pty per device at DIR/imu440 ..., DIR/can, DIR/out-can")
    p.add_argument("--imu", help="the IMU-440's serial port (path or pyserial URL)")
    p.add_argument("--gps", help="the Superstar II's serial port")
    p.add_argument("--compass", help="the KVH C100's serial port")
    p.add_argument("--can", help="the bus the capture's CAN frames go onto (python-can spec)")
    p.add_argument("--out-can", help="the bus the unit writes (python-can spec), recorded and checked")
    p.add_argument("--out-serial", action="append", default=[], metavar="NAME=PORT", type=_out_serial,
                   help="a serial port the unit writes, recorded as out-NAME (the plan's outputs.NAME)")
    p.add_argument("--devices", type=_device_list,
                   help="play only these of the capture's devices (imu440,superstar2,kvh,can)")
    p.add_argument("--plan", type=Path, help="a test plan (TOML): faults, unit, checks")
    p.add_argument("--speed", type=number_arg(), help="replay speed factor (default 1)")
    p.add_argument("--from", dest="start", type=number_arg(above=-1e-12),
                   help="begin S s into the capture")
    p.add_argument("--to", dest="stop", type=number_arg(), help="end S s into the capture")
    p.add_argument("--loop", type=number_arg(int), help="play the window N times")
    p.add_argument("--open-timeout", type=number_arg(),
                   help=f"s the unit may take to open every port (default {DEFAULT_OPEN_TIMEOUT:g})")
    p.add_argument("--json", action="store_true", help="print the report as JSON, not a table")
    p.add_argument("--junit", type=Path, help="write the checks as JUnit XML")
    p.add_argument("--png", type=Path, help="write the latency plot (default: beside -o, .png)")
    p.add_argument("-o", "--output", type=Path, help="RESULT.mcap: stimulus as sent, outputs, faults")
    p.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                   help="serve the stimulus as it is sent to Foxglove over a WebSocket (default "
                        "127.0.0.1:8765; docs/live-view.md)")
    p.add_argument("--live-allow-remote", action="store_true",
                   help="let --live serve beyond this machine (the view has no access control)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from tools.bench import checks, report
    from tools.bench import plan as plans
    from tools.bench import run as bench

    plan = plans.load(args.plan) if args.plan is not None else plans.Plan()
    plan = _with_outputs(plan, dict(args.out_serial))
    capture = args.capture or plan.capture
    if capture is None:
        raise UserError("no capture: give CAPTURE or capture in the plan")
    if not Path(capture).is_file():
        raise UserError(f"cannot read {capture}: no such file")
    ports_dir = args.ports_dir or plan.ports_dir
    targets = {d: v for d, v in (("imu440", args.imu), ("superstar2", args.gps), ("kvh", args.compass)) if v}
    if ports_dir is not None and (targets or args.can or args.out_can or args.out_serial):
        raise UserError("give --ports-dir or the ports (--imu, --gps, --compass, --can, --out-can, "
                        "--out-serial), not both")
    if ports_dir is None and (targets or args.can):
        lacking = [s.name for s in plan.outputs if s.port is None]
        if lacking:
            raise UserError(f"no port for the output {lacking[0]}: give --out-serial {lacking[0]}=PORT")
    if ports_dir is None and not targets and plan.unit is None:
        raise UserError("no ports: give --ports-dir DIR or --imu / --gps / --compass")
    outputs = [p for p in (args.output, args.junit, args.png) if p is not None]
    for p in outputs:
        check_output(p, [capture])
    if len({str(Path(p).resolve()) for p in outputs}) != len(outputs):
        raise UserError("-o, --junit and --png must be different files")
    png_path = args.png or (args.output.with_suffix(".png") if args.output is not None else None)
    start = args.start if args.start is not None else plan.start
    stop = args.stop if args.stop is not None else plan.stop
    if start is not None and stop is not None and not stop > start:
        raise UserError("--to must be after --from")
    options = bench.Options(
        capture=Path(capture), ports_dir=ports_dir, targets=targets, can_bus=args.can, out_can=args.out_can,
        speed=args.speed or plan.speed or 1.0, start=start, stop=stop, loop=args.loop or plan.loop or 1,
        open_timeout=args.open_timeout or plan.open_timeout or DEFAULT_OPEN_TIMEOUT,
        devices=args.devices or plan.devices, plan=plan, status=sys.stderr)
    prepared = bench.prepare(options)
    bench.check_load(prepared, options.speed)

    from tools.logger.live_feed import ReplayLive

    live = ReplayLive.serve(args.live, args.live_allow_remote)  # binds the port: before any port is made
    options.live = live

    def announce(ports: dict[str, str]) -> None:
        for name, where in ports.items():
            print(f"replay: {name} {where}", file=sys.stderr, flush=True)

    with tempfile.TemporaryDirectory(prefix="navhil-replay-") as tmp, live or contextlib.nullcontext():
        if options.ports_dir is None and not targets:  # a plan's unit, no ports given: the bench's own
            options.ports_dir = Path(tmp) / "ports"
        outcome = bench.run(options, prepared, Path(tmp), announce)
        results = checks.evaluate(outcome, plan.checks)  # a record check reads the unit's files here
    rep = report.build(outcome, results)
    if args.output is not None:
        bench.write_result(outcome, args.output, rep)
    if args.junit is not None:
        report.junit(rep, args.junit)
    if png_path is not None and report.png(rep, results, png_path) is not None:
        rep["png"] = str(png_path)
    if args.json:
        print(json.dumps(rep, default=_plain))
    else:
        print(report.table(rep))
    return 0 if rep["passed"] else 1


def _out_serial(text: str) -> tuple[str, str]:
    from tools.bench.plan import output_name

    name, eq, port = text.partition("=")
    if not eq or not port:
        raise argparse.ArgumentTypeError(f"must be NAME=PORT, not {text!r}")
    try:
        return output_name(name, "--out-serial"), port
    except UserError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("--out-serial: ")) from None


def _with_outputs(plan: Any, ports: dict[str, str]) -> Any:
    """The plan with ``--out-serial`` ports: an output of the plan takes its port, another is added
    (recorded, not decoded)."""
    import dataclasses

    from tools.bench.plan import SerialOutput

    if not ports:
        return plan
    outputs = [dataclasses.replace(s, port=ports.pop(s.name)) if s.name in ports else s for s in plan.outputs]
    outputs += [SerialOutput(name, port=port) for name, port in ports.items()]
    return dataclasses.replace(plan, outputs=tuple(outputs))


def _device_list(text: str) -> tuple[str, ...]:
    from tools.bench.plan import check_devices

    try:
        return check_devices([d.strip() for d in text.split(",") if d.strip()] or [""], "--devices")
    except UserError as e:
        raise argparse.ArgumentTypeError(str(e).removeprefix("--devices: ")) from None


def _plain(v: object) -> object:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return str(v)
