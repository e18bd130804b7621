"""``navhil info FILE.mcap [--json]``: what a capture holds: channels, message counts, rates, time span,
the decoders' statistics on its raw channels, and the gaps in each decoded channel.

A raw channel has no gaps of its own (``null`` in the JSON, ``-`` in the table): its times are those of
the port's reads, which come in bursts and pauses of the port's and the operating system's making, not
at the device's rate. A device that stopped sending shows as a gap in the channels decoded from it."""

from __future__ import annotations

import argparse
import json
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from tools.arguments import number_arg
from tools.capture import Capture, describe

GAP_FACTOR = 5.0  # an interval this many times the channel's median interval is a gap ...
MIN_GAP = 0.05  # s ... and never shorter than this (reads of one packet come in bursts)
GAPS_LISTED = 5  # the longest, per channel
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


def gaps(t: np.ndarray, factor: float = GAP_FACTOR) -> list[dict[str, float]]:
    """Intervals of the ascending times ``t`` (s) longer than ``factor`` median intervals (and
    ``MIN_GAP``), longest first: {"t": start of the gap, "length": s}."""
    if len(t) < 3:
        return []
    dt = np.diff(t)
    positive = dt[dt > 0]
    if not len(positive):
        return []
    limit = max(factor * float(np.median(positive)), MIN_GAP)
    idx = np.flatnonzero(dt > limit)
    order = idx[np.argsort(-dt[idx], kind="stable")]
    return [{"t": float(t[i]), "length": float(dt[i])} for i in order]


def info(path: str | Path, gap_factor: float = GAP_FACTOR) -> dict[str, Any]:
    """The report ``navhil info`` prints, as a dict (times in s on the capture clock)."""
    with Capture(path) as c:
        damage = c.verify()  # every chunk opened once: all of the damage is listed, not what a read met
        topics = c.topics()
        times = c.times(topics)
        channels = []
        for topic, (schema, _) in sorted(topics.items()):
            t = times[topic]
            span = float(t[-1] - t[0]) if len(t) else 0.0
            found = None if not schema else gaps(t, gap_factor)  # raw reads: see the module's docstring
            channels.append({
                "topic": topic, "schema": schema or "(raw bytes)", "messages": len(t),
                "start": float(t[0]) if len(t) else None, "end": float(t[-1]) if len(t) else None,
                "rate_hz": (len(t) - 1) / span if span > 0 else None,
                "gaps": None if found is None else len(found),
                "gap_time": None if found is None else sum(g["length"] for g in found),
                "longest_gaps": None if found is None else found[:GAPS_LISTED]})
        starts = [ch["start"] for ch in channels if ch["start"] is not None]
        ends = [ch["end"] for ch in channels if ch["end"] is not None]
        decoders = {d: c.decoder_stats(d) for d in c.raw_devices()}
        t0 = min(starts) if starts else 0.0
        t1 = max(ends) if ends else 0.0
        return {
            "file": str(path), "complete": c.complete, "origin_ns": c.origin_ns,
            "start_utc": _utc(c.origin_ns + round(t0 * 1e9)) if starts else None,
            "start": t0, "end": t1, "duration": t1 - t0, "messages": sum(ch["messages"] for ch in channels),
            "source": c.metadata.get("source", ""), "software": c.metadata.get("software", ""),
            "devices": c.devices, "channels": channels, "decoders": decoders, "damage": damage,
        }


def _utc(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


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
