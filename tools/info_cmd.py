"""``navhil info FILE.mcap [--json]``: what a capture holds (``tools.capture.info``): channels, message
counts, rates, time span, the decoders' statistics on its raw channels, and the gaps in each decoded
channel. A raw channel has no gaps of its own (``null`` in the JSON, ``-`` in the table). Exit 1 when the
capture is truncated or damaged."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from tools.arguments import number_arg
from tools.capture.info import GAP_FACTOR, info
from tools.capture.reader import describe

EXIT_INCOMPLETE = 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="channels, counts, rates, span, decoder statistics and gaps of a capture")
    p.add_argument("file", help="the capture (.mcap)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--gap-factor", type=number_arg(above=1.0), default=GAP_FACTOR,
                   help=f"a gap is an interval over this many median intervals (default {GAP_FACTOR:g})")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    report = info(args.file, args.gap_factor)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(render(report))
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



def render(r: dict[str, Any]) -> str:
    """The report as text for a terminal."""
    lines = [f"{r['file']}: {'complete' if r['complete'] else 'TRUNCATED (read up to where it ends)'}, "
             f"{r['messages']} messages, {r['duration']:.3f} s from t = {r['start']:.3f} s"
             + (f" ({r['start_utc']})" if r["start_utc"] else ""),
             f"source: {r['source']}   software: {r['software']}"]
    for d in r.get("damage", []):
        lines.append(f"DAMAGED: {describe(d)}")
    for name, dev in sorted(r["devices"].items()):
        detail = ", ".join(f"{k} {v}" for k, v in dev.items() if k in ("baud", "file", "format", "chosen"))
        lines.append(f"device {name}: {detail}")
        if "time" in dev:
            lines.append(f"  times: {dev['time']}")
    width = max([len(ch["topic"]) for ch in r["channels"]] + [5])
    lines.append(f"{'topic':<{width}}  {'schema':<24} {'messages':>9} {'rate Hz':>9} {'span s':>10} "
                 f"{'gaps':>5}")
    for ch in r["channels"]:
        rate = f"{ch['rate_hz']:.2f}" if ch["rate_hz"] is not None else "-"
        span = f"{ch['end'] - ch['start']:.3f}" if ch["start"] is not None else "-"
        n_gaps = "-" if ch["gaps"] is None else ch["gaps"]
        lines.append(f"{ch['topic']:<{width}}  {ch['schema']:<24} {ch['messages']:>9} {rate:>9} {span:>10} "
                     f"{n_gaps:>5}")
    for name, stats in sorted(r["decoders"].items()):
        lines.append(f"decoder {name}: " + ", ".join(f"{k} {v}" for k, v in stats.items()))
    for ch in r["channels"]:
        if ch["gaps"]:
            longest = ", ".join(f"{g['length']:.3f} s at {g['t']:.3f}" for g in ch["longest_gaps"])
            lines.append(f"gaps {ch['topic']}: {ch['gaps']} ({ch['gap_time']:.3f} s); longest {longest}")
    return "\n".join(lines)
