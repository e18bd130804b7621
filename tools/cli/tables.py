"""Text tables the commands print: a capture's info report (``navhil info``) and the outage errors in the
paper's layout (``navhil evaluate``, ``benchmarks/hybrid_tables.py``)."""

from __future__ import annotations

import math
from typing import Any

from tools.capture.reader import describe


def outage_table(result: dict[str, Any]) -> str:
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


def info_text(r: dict[str, Any]) -> str:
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
    for name in r.get("undecoded", ()):
        lines.append(f"decoder {name}: none in this version (its raw bytes are kept, not decoded)")
    for ch in r["channels"]:
        if ch["gaps"]:
            longest = ", ".join(f"{g['length']:.3f} s at {g['t']:.3f}" for g in ch["longest_gaps"])
            lines.append(f"gaps {ch['topic']}: {ch['gaps']} ({ch['gap_time']:.3f} s); longest {longest}")
    return "\n".join(lines)
