"""``navhil evaluate CAPTURE``: every method through the same GPS outages of a capture, measured against
its ``/truth/*``: per outage the maximum and RMS horizontal error, and their means (the layout of the
paper's tables 1-3), as a table or ``--json``; ``--plots DIR`` draws each outage and the error in time.

Outage starts given with ``--outages`` must fit: from the navigator's alignment (before it no method has
a solution) to the end of the capture and its truth, one after the other. Anything else is refused
before the methods run; the message names the span and the latest start that fits. A cell without a
solution in its outage (an IMU gap, say) is ``-`` in the table and ``null`` in the JSON."""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from drivers.frames import Frame
from fusion import methods, navigator, outages
from tools.arguments import number_arg
from tools.capture import Capture
from tools.errors import UserError

EXIT_NO_SOLUTION = 1  # printed, but some method had no solution in some outage


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="methods through GPS outages against the capture's truth")
    p.add_argument("capture", help="an MCAP capture with /truth/* (navhil simulate, navhil import)")
    p.add_argument("--methods", default="kf,ukf",
                   help="comma-separated, of: " + ", ".join(methods.names()))
    p.add_argument("--outage-length", type=number_arg(), default=45.0, help="seconds (default 45)")
    p.add_argument("--outages", default="auto",
                   help="auto (spread over the drive), real (the capture's own GPS outages, each stretched "
                        "to --outage-length), or comma-separated starts in s from the capture's start")
    p.add_argument("--count", type=number_arg(int), default=8,
                   help="with --outages auto: how many (default 8)")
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


def parse_starts(text: str, option: str = "--outages") -> list[float] | str:
    """``auto``, ``real`` or the comma-separated outage starts (s, finite, >= 0) of ``option``."""
    if text in ("auto", "real"):
        return text
    try:
        starts = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise UserError(f"{option} takes auto, real or comma-separated seconds, not {text!r}") from None
    if not starts or any(not math.isfinite(s) or s < 0 for s in starts):
        raise UserError(f"{option} takes auto, real or comma-separated seconds >= 0, not {text!r}")
    return starts


def check_starts(path: str | Path, starts: Sequence[float], length: float, span: float,
                 aligned: float | None) -> None:
    """Refuse outages (starts in s from the capture's start, ``length`` s each) that do not fit: ones that
    start before the navigator aligns (``aligned``, None: never), run past ``span`` (s of frames and
    truth both) or overlap another."""
    if aligned is None:
        raise UserError(f"{path}: the navigator never aligns (no usable GPS fix), so no method has a "
                        "solution to lose in an outage")
    earliest, latest = math.ceil(aligned * 10.0) / 10.0, math.floor((span - length) * 10.0) / 10.0
    if span - length < aligned:
        raise UserError(f"{path} has solutions from {aligned:.1f} to {span:.1f} s: too short for a "
                        f"{length:g} s outage")
    for s in starts:
        if s < aligned:
            raise UserError(f"the outage at {s:g} s starts before the navigator aligns at {aligned:.1f} s "
                            f"(its first usable GPS fix): give starts from {earliest:g} to {latest:g} s")
        if s + length > span + 1e-9:
            raise UserError(f"the {length:g} s outage at {s:g} s runs past the end of {path} (0 to "
                            f"{span:.1f} s): the latest start that fits is {latest:g} s")
    for a, b in itertools.pairwise(sorted(starts)):
        if b < a + length:
            raise UserError(f"the outages at {a:g} and {b:g} s overlap ({length:g} s each): give starts at "
                            f"least {length:g} s apart")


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


def load(path: str | Path, damage: list[dict[str, Any]] | None = None
         ) -> tuple[list[Frame], np.ndarray, navigator.NavConfig]:
    """A capture's frames, truth and navigator settings; one clear error when it has no truth. The
    damaged parts the reading skipped go into ``damage`` when a list is given."""
    with Capture(path) as c:
        truth = c.solutions("truth")
        if len(truth) < 2:
            raise UserError(f"{path} has no /truth/* channels: evaluation needs a reference "
                            "(navhil simulate and navhil import write one)")
        frames = list(c.frames())
        config = nav_config(c.metadata)
        if damage is not None:
            damage.extend(c.damage())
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
    or "real" (the capture's own GPS outages, each stretched to at least ``length`` s, those that then
    fit in the capture). Given starts that do not fit are refused (``check_starts``) before any method
    runs."""
    damage: list[dict[str, Any]] = []
    frames, truth, config = load(path, damage)
    t0 = next(f.t for f in frames if f.t is not None)
    t_end = max(f.t for f in frames if f.t is not None)
    span = min(t_end, float(truth["t"][-1])) - t0  # where both the methods and their truth are
    lengths: float | list[float] = length
    fix_times = outages.gps_fix_times(frames) - t0
    if starts == "auto" or starts is None:
        starts = outages.auto_outages(t_end - t0, fix_times, length, count)
    elif starts == "real":  # a stretched outage must fit too, or its error would be of a shorter one
        found = [(s, n) for s, n in outages.real_outages(fix_times, length) if s + n <= span]
        starts, lengths = [s for s, _ in found], [n for _, n in found]
    else:
        aligned = outages.alignment_time(frames, config)
        check_starts(path, starts, length, span, None if aligned is None else aligned - t0)
    if not starts:
        raise UserError(f"{path}: no room for a {length:g} s outage with enough GPS before it "
                        "(or no real outage); give --outages explicitly")
    result = outages.evaluate(frames, truth, list(starts), list(methods), lengths, config,
                              keep_solutions=keep_solutions)
    result["capture"] = str(path)
    result["t0"] = t0
    if damage:  # parts of the capture skipped as damaged (each told on stderr too)
        result["damage"] = damage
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

    def cell(value: float, w: int) -> str:
        return f"{value:>{w}.2f}" if math.isfinite(value) else f"{'-':>{w}}"

    def cells(values: dict[str, dict[str, float]]) -> str:
        return "".join(cell(values[m]["max"], width - half) + cell(values[m]["rms"], half) for m in methods)

    for i, row in enumerate(result["outages"], 1):
        lines.append(f"{'Out. ' + str(i):<9}{row['start']:>8.0f} " + cells(row["methods"]))
    lines.append(f"{'Mean':<9}{'':>8} " + cells(result["mean"]))
    return "\n".join(lines)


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
    methods = parse_methods(args.methods)
    starts = parse_starts(args.outages)
    plots = None
    if args.plots:  # refused before the work, not after it
        from tools.plot_cmd import check_folder, pyplot

        pyplot("evaluate --plots")
        plots = check_folder(args.plots, "--plots")
    result = evaluate_capture(args.capture, methods, args.outage_length, starts, args.count,
                              keep_solutions=plots is not None)
    shown = {k: v for k, v in result.items() if k not in ("solutions", "truth")}
    if args.json:
        print(json.dumps(json_ready(shown), indent=2, allow_nan=False))
    else:
        print(f"{args.capture}: horizontal error in {args.outage_length:g} s GPS outages (m)")
        print(table(shown))
    sys.stdout.flush()  # the table stays on the terminal whatever happens to the plots
    missing = unscored(result)
    for line in missing:
        print(f"navhil evaluate: warning: {line}", file=sys.stderr)
    if plots is not None:
        from tools.evaluate_plots import write_plots

        for path in write_plots(result, plots):
            print(f"wrote {path}", file=sys.stderr)
    return EXIT_NO_SOLUTION if missing else 0
