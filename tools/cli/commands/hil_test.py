"""``navhil hil-test CAPTURE [--json] [--speed X] [--duration S]``: replay a capture into the real logger and
check what it recorded (``tools.logger.bench``): per device frames sent, received, lost, duplicated and
altered (all three must be 0), and the arrival-time error of each frame's first byte against the
schedule (us: p50, p99, max), as a table or ``--json``. Exit 1 when anything was lost, duplicated or
altered, or when a device's replayed bytes hold no frame at all (nothing was tested): each device's
``problems`` in the JSON, a note on its line of the table.

The logger and the replay run as children that end when this process does, even by SIGKILL (a parent-
death signal); SIGTERM, SIGHUP and SIGINT stop them, remove the temporary folder (``navhil-hil-*``) and
exit 130.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tools.cli.arguments import number_arg
from tools.errors import UserError
from tools.logger.bench import NO_FRAMES, compare, failed, problems, replay_into_logger, schedules
from tools.logger.config import FLAGS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hil-test", help="replay a capture into the real logger over ptys and compare")
    p.add_argument("capture", type=Path, help="the capture (.mcap) whose raw channels are replayed, or a "
                                              "split drive's parts (a folder or a glob)")
    p.add_argument("--json", action="store_true", help='print {"devices": {...}} as JSON, not a table')
    p.add_argument("--speed", type=number_arg(), default=1.0, help="replay speed factor (default 1)")
    p.add_argument("--duration", type=number_arg(), help="replay only the first S seconds of the capture")
    p.set_defaults(run=run)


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
