"""``navhil evaluate CAPTURE``: every method through the same GPS outages of a capture, measured against
its ``/truth/*``: per outage the maximum and RMS horizontal error, and their means (the layout of the
paper's tables 1-3), as a table or ``--json``; ``--plots DIR`` draws each outage and the error in time."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from drivers.frames import Frame
from fusion import methods, navigator, outages
from tools.capture import Capture
from tools.errors import UserError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="methods through GPS outages against the capture's truth")
    p.add_argument("capture", help="an MCAP capture with /truth/* (navhil simulate, navhil import)")
    p.add_argument("--methods", default="kf,ukf",
                   help="comma-separated, of: " + ", ".join(methods.names()))
    p.add_argument("--outage-length", type=float, default=45.0, help="seconds (default 45)")
    p.add_argument("--outages", default="auto",
                   help="auto (spread over the drive), real (the capture's own GPS outages, each stretched "
                        "to --outage-length), or comma-separated starts in s from the capture's start")
    p.add_argument("--count", type=int, default=8, help="with --outages auto: how many (default 8)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plots", metavar="DIR", help="write per-outage trajectory and error plots here")
    p.set_defaults(run=run)


def parse_methods(text: str) -> list[str]:
    names = [m.strip() for m in text.split(",") if m.strip()]
    unknown = [m for m in names if not methods.known(m)]
    if unknown or not names:
        raise UserError(f"unknown method {', '.join(unknown) or '(none given)'}; "
                        f"known: {', '.join(methods.names())}")
    return names


def parse_starts(text: str) -> list[float] | str:
    if text in ("auto", "real"):
        return text
    try:
        starts = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise UserError(f"--outages takes auto, real or comma-separated seconds, not {text!r}") from None
    if not starts or any(not math.isfinite(s) or s < 0 for s in starts):
        raise UserError(f"--outages takes auto, real or comma-separated seconds >= 0, not {text!r}")
    return starts


RATE_TOLERANCE = 0.01  # an IMU within 1 % of the navigator's rate is taken at that nominal rate


def nav_config(metadata: dict[str, Any]) -> navigator.NavConfig:
    """The navigator's settings for a capture: the compass declination (``declination_deg``, east
    positive) and IMU mounting (``imu_mount``: C_s^b rows) its producer recorded, over the defaults."""
    fields: dict[str, Any] = {}
    try:
        if "declination_deg" in metadata:
            fields["declination"] = math.radians(float(metadata["declination_deg"]))
        if "imu_mount" in metadata:
            fields["mount"] = tuple(tuple(float(x) for x in row) for row in metadata["imu_mount"])
    except (TypeError, ValueError):
        raise UserError("the capture's declination_deg / imu_mount metadata is malformed") from None
    return navigator.NavConfig(**fields)


def load(path: str | Path) -> tuple[list[Frame], np.ndarray, navigator.NavConfig]:
    """A capture's frames, truth and navigator settings; one clear error when it has no truth."""
    with Capture(path) as c:
        truth = c.solutions("truth")
        if len(truth) < 2:
            raise UserError(f"{path} has no /truth/* channels: evaluation needs a reference "
                            "(navhil simulate and navhil import write one)")
        frames = list(c.frames())
        config = nav_config(c.metadata)
    if not frames:
        raise UserError(f"{path}: no device frames decode from its raw channels")
    rate = navigator.imu_rate(frames)
    if rate is not None and abs(rate / config.imu_rate - 1.0) > RATE_TOLERANCE:
        config = config.at_rate(rate)  # e.g. an imported 120 Hz IMU; near 100 Hz: the nominal rate
    return frames, truth, config


def evaluate_capture(path: str | Path, methods: Sequence[str] = ("kf", "ukf"), length: float = 45.0,
                     starts: Sequence[float] | str = "auto", count: int = 8,
                     keep_solutions: bool = False) -> dict[str, Any]:
    """The ``--json`` result for one capture (also what ``navhil batch --run evaluate`` gathers).
    ``starts``: outage starts (s from the capture's start), or "auto" (``count`` spread over the drive)
    or "real" (the capture's own GPS outages, each stretched to at least ``length`` s)."""
    frames, truth, config = load(path)
    t0 = next(f.t for f in frames if f.t is not None)
    lengths: float | list[float] = length
    fix_times = outages.gps_fix_times(frames) - t0
    if starts == "auto" or starts is None:
        t_end = max(f.t for f in frames if f.t is not None)
        starts = outages.auto_outages(t_end - t0, fix_times, length, count)
    elif starts == "real":
        found = outages.real_outages(fix_times, length)
        starts, lengths = [s for s, _ in found], [n for _, n in found]
    if not starts:
        raise UserError(f"{path}: no room for a {length:g} s outage with enough GPS before it "
                        "(or no real outage); give --outages explicitly")
    result = outages.evaluate(frames, truth, list(starts), list(methods), lengths, config,
                              keep_solutions=keep_solutions)
    result["capture"] = str(path)
    result["t0"] = t0
    if keep_solutions:
        result["truth"] = truth
    return result


def table(result: dict[str, Any]) -> str:
    """The paper's layout: one row per outage, Max and RMS per method, a mean row (m)."""
    methods = list(result["mean"])
    half = 8
    width = max(2 * half, *(len(m) + 2 for m in methods))
    lead = f"{'':<9}{'':>8} "
    lines = [f"{'outage':<9}{'start s':>8} " + "".join(f"{m:>{width}}" for m in methods),
             lead + "".join(f"{'Max':>{width - half}}{'RMS':>{half}}" for _ in methods)]

    def cells(values: dict[str, dict[str, float]]) -> str:
        return "".join(f"{values[m]['max']:>{width - half}.2f}{values[m]['rms']:>{half}.2f}" for m in methods)

    for i, row in enumerate(result["outages"], 1):
        lines.append(f"{'Out. ' + str(i):<9}{row['start']:>8.0f} " + cells(row["methods"]))
    lines.append(f"{'Mean':<9}{'':>8} " + cells(result["mean"]))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    methods = parse_methods(args.methods)
    starts = parse_starts(args.outages)
    if args.outage_length <= 0:
        raise UserError("--outage-length must be positive")
    result = evaluate_capture(args.capture, methods, args.outage_length, starts, args.count,
                              keep_solutions=bool(args.plots))
    if args.plots:
        from tools.evaluate_plots import write_plots

        for path in write_plots(result, Path(args.plots)):
            print(f"wrote {path}", file=sys.stderr)
        result.pop("solutions", None)
        result.pop("truth", None)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{args.capture}: horizontal error in {args.outage_length:g} s GPS outages (m)")
        print(table(result))
    return 0
