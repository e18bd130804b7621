"""``navhil info FILE.mcap [--json]``: what a capture (or a split drive's parts, a folder or a glob, read as
one) holds (``tools.capture.info``): channels, message
counts, rates, time span, the decoders' statistics on its raw channels, and the gaps in each decoded
channel. A raw channel has no gaps of its own (``null`` in the JSON, ``-`` in the table). Exit 1 when the
capture is truncated or damaged."""

from __future__ import annotations

import argparse
import json
import sys

from tools.capture.info import GAP_FACTOR, info
from tools.cli.arguments import number_arg
from tools.cli.tables import info_text

EXIT_INCOMPLETE = 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="channels, counts, rates, span, decoder statistics and gaps of a capture")
    p.add_argument("file", help="the capture (.mcap), or a split drive's parts: a folder or a glob")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--gap-factor", type=number_arg(above=1.0), default=GAP_FACTOR,
                   help=f"a gap is an interval over this many median intervals (default {GAP_FACTOR:g})")
    p.set_defaults(run=run)


def gps_time_text(report: dict) -> str:
    """The line on the host clock against GPS time (the last ``/time/gps`` estimate)."""
    g = report.get("gps_time")
    if not g:
        return "gps time: no fix with a date (no /time/gps channel)"
    sync = report.get("clock_sync") or {}
    kept = [name for name, on in (("chrony", sync.get("chrony_running")), ("PPS", sync.get("pps"))) if on]
    return (f"gps time: host clock - GPS = {g['offset_s']:+.6f} s, drift {g['drift_ppm']:+.2f} ppm, over "
            f"{g['fixes']} fixes from {g['device']}"
            + (f"; host clock kept by {' and '.join(kept)}" if kept else ""))


def run(args: argparse.Namespace) -> int:
    report = info(args.file, args.gap_factor)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(info_text(report))
        print(gps_time_text(report))
    if not report["complete"]:
        print(f"navhil info: {args.file} is truncated (no MCAP summary): read up to where it ends",
              file=sys.stderr)
    if report["damage"]:
        lost = [d["messages_lost"] for d in report["damage"]]
        known = sum(n for n in lost if n is not None)
        print(f"navhil info: {args.file} has {len(lost)} damaged part(s), skipped: {known} messages lost"
              + (" and more that no index counts" if None in lost else "")
              + f" (navhil recover {args.file} -o NEW.mcap keeps the rest)", file=sys.stderr)
    return EXIT_INCOMPLETE if not report["complete"] or report["damage"] else 0
