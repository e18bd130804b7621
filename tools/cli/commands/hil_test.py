"""``navhil hil-test CAPTURE [--json] [--speed X] [--duration S]``: the bench (``tools.bench``) with its
shipped plan ``docs/plans/hil-test.toml`` (``tools.bench.logger_unit``): the capture replayed into navhil's
own logger and what it recorded compared with what the bench sent: per device frames sent, received,
lost, duplicated and altered (all three must be 0), and the arrival-time error of each frame's first byte
against its send time (us: p50, p99, max), as a table or ``--json`` (``{"devices": {...}}``, and
``"damage"`` when chunks of the capture did not verify). Exit 1 when anything was lost, duplicated or
altered, or when a device's replayed bytes hold no frame at all (nothing was tested): each device's
``problems`` in the JSON, a note on its line of the table.

The logger and the bench's port process end when this process does, even by SIGKILL (a parent-death
signal); SIGTERM, SIGHUP and SIGINT stop them, remove the temporary folder (``navhil-hil-*``) and exit 130.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from tools.cli.arguments import number_arg


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hil-test", help="replay a capture into the real logger over ptys and compare")
    p.add_argument("capture", type=Path, help="the capture (.mcap) whose raw channels are replayed, or a "
                                              "split drive's parts (a folder or a glob)")
    p.add_argument("--json", action="store_true", help='print {"devices": {...}} as JSON, not a table')
    p.add_argument("--speed", type=number_arg(), default=1.0, help="replay speed factor (default 1)")
    p.add_argument("--duration", type=number_arg(), help="replay only the first S seconds of the capture")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from tools.bench import checks, logger_unit, report
    from tools.bench import run as bench

    plan = logger_unit.load_plan()
    options = bench.Options(capture=args.capture, speed=args.speed, duration=args.duration, plan=plan)
    prepared = bench.prepare(options)
    bench.check_load(prepared, args.speed)
    with tempfile.TemporaryDirectory(prefix="navhil-hil-") as tmp:
        outcome = logger_unit.run(options, prepared, Path(tmp))
        results = checks.evaluate(outcome, plan.checks)  # while the logger's capture is there
    logger_unit.finished(outcome)
    (result,) = results
    devices = result.row["devices"]
    out: dict = {"devices": devices}
    if prepared.damage:  # only then: the report's keys are a contract ({"devices"})
        out["damage"] = prepared.damage
    if args.json:
        print(json.dumps(out))
    else:
        s = prepared.schedules
        span = max(x[-1][0] for x in s.values()) - min(x[0][0] for x in s.values())
        print(f"hil-test: {args.capture} ({span:.1f} s) replayed at {args.speed:g}x into navhil log")
        print(report.record_table(devices))
        bad = [f"{name}: {', '.join(d['problems'])}" for name, d in devices.items() if d["problems"]]
        print("hil-test: FAILED: " + "; ".join(bad) if bad else "hil-test: OK")
    return 0 if result.passed else 1
