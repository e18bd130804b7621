"""``navhil evaluate CAPTURE``: every method through the same GPS outages of a capture, measured against
its ``/truth/*``: per outage the maximum and RMS horizontal error, and their means (the layout of the
paper's tables 1-3), as a table or ``--json``; ``--plots DIR`` draws each outage and the error in time.

Outage starts given with ``--outages`` must fit: from the navigator's alignment (before it no method has
a solution) to the end of the capture and its truth, one after the other. Anything else is refused
before the methods run; the message names the span and the latest start that fits. A cell without a
solution in its outage (an IMU gap, say) is ``-`` in the table and ``null`` in the JSON. ``--imu-noise auto``
identifies the filters' IMU noise at the capture's standstill before the navigator aligns (an imported
IMU is not an IMU-440), and says on stderr what it found."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from fusion import methods
from tools.capture.evaluation import IMU_NOISE, evaluate_capture
from tools.cli.arguments import number_arg, parse_methods, parse_starts
from tools.cli.tables import outage_table
from tools.errors import UserError

EXIT_NO_SOLUTION = 1  # printed, but some method had no solution in some outage


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="methods through GPS outages against the capture's truth")
    p.add_argument("capture", nargs="?",
                   help="an MCAP capture with /truth/* (navhil simulate, navhil import)")
    p.add_argument("--methods", default="kf,ukf",
                   help="comma-separated, [DENOISE-]CORE[-AID...]; 'list' prints every name (of: "
                        + ", ".join(methods.names()) + ")")
    p.add_argument("--outage-length", type=number_arg(), default=45.0, help="seconds (default 45)")
    p.add_argument("--outages", default="auto",
                   help="auto (spread over the drive), real (the capture's own GPS outages, each stretched "
                        "to --outage-length), or comma-separated starts in s from the capture's start")
    p.add_argument("--count", type=number_arg(int), default=8,
                   help="with --outages auto: how many (default 8)")
    p.add_argument("--imu-noise", choices=IMU_NOISE, default="imu440",
                   help="the filters' IMU noise: imu440 (the datasheet's, default) or auto (identified "
                        "at the capture's standstill before alignment)")
    p.add_argument("--config", metavar="RIG.toml",
                   help="the rig's configuration file: its [odometer] names where the -odo methods find the "
                        "vehicle's speed on /can/raw (ccvs1, a DBC signal or obd2; default J1939 CCVS1)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plots", metavar="DIR", help="write per-outage trajectory and error plots here")
    p.set_defaults(run=run)


def json_ready(value: Any) -> Any:
    """``value`` with every NaN or infinite float as None: ``--json`` prints JSON, which has no NaN."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def unscored(result: dict[str, Any]) -> list[str]:
    """One line per outage in which some method has no solution (its cells are NaN)."""
    out = []
    for i, row in enumerate(result["outages"], 1):
        empty = [m for m, v in row["methods"].items() if not math.isfinite(v["max"])]
        if empty:
            out.append(f"outage {i} at {row['start']:g} s: no {', '.join(empty)} solution inside it (no IMU "
                       "data?): no error for it, and no mean")
    return out


def run(args: argparse.Namespace) -> int:
    if args.methods == "list":
        print("\n".join(methods.names()))
        return 0
    if args.capture is None:
        raise UserError("give the capture to evaluate (or --methods list for the method names)")
    chosen = parse_methods(args.methods)
    starts = parse_starts(args.outages)
    source = None
    if args.config is not None:  # a bad DBC, message or signal: one line, before the capture is read
        from tools.logger import config as rig_config

        source = rig_config.speed_source(rig_config.load(args.config), args.config)
    plots = None
    if args.plots:  # refused before the work, not after it
        from tools.cli.plots import check_folder, pyplot

        pyplot("evaluate --plots")
        plots = check_folder(args.plots, "--plots")
    result = evaluate_capture(args.capture, chosen, args.outage_length, starts, args.count,
                              keep_solutions=plots is not None, imu_noise=args.imu_noise,
                              speed_source=source)
    noise = result.get("imu_noise")
    if noise is not None:
        print("navhil evaluate: " + (
            f"IMU noise identified at rest from {noise['start']:.1f} to {noise['end']:.1f} s: accelerometers "
            + ", ".join(f"{v:.3f}" for v in noise["accel_vrw_m_s_sqrt_h"]) + " m/s/sqrt(h), gyros "
            + ", ".join(f"{v:.3f}" for v in noise["gyro_arw_deg_sqrt_h"]) + " deg/sqrt(h)"
            if noise["identified"] else f"IMU noise not identified ({noise['reason']}): the IMU-440's"),
            file=sys.stderr)
    shown = {k: v for k, v in result.items() if k not in ("solutions", "truth")}
    if args.json:
        print(json.dumps(json_ready(shown), indent=2, allow_nan=False))
    else:
        print(f"{args.capture}: horizontal error in {args.outage_length:g} s GPS outages (m)")
        print(outage_table(shown))
    sys.stdout.flush()  # the table stays on the terminal whatever happens to the plots
    missing = unscored(result)
    for line in missing:
        print(f"navhil evaluate: warning: {line}", file=sys.stderr)
    if plots is not None:
        from tools.cli.evaluate_plots import write_plots

        for path in write_plots(result, plots):
            print(f"wrote {path}", file=sys.stderr)
    return EXIT_NO_SOLUTION if missing else 0
