"""What a capture holds, as the report ``navhil info`` prints and ``navhil batch --run info`` sums up:
channels, message counts, rates, time span, the decoders' statistics on its raw channels, the gaps in
each decoded channel and the damage the reading skipped.

A raw channel has no gaps of its own (``None``): its times are those of the port's reads, which come in
bursts and pauses of the port's and the operating system's making, not at the device's rate. A device
that stopped sending shows as a gap in the channels decoded from it."""

from __future__ import annotations

from collections import deque
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from drivers import registry
from tools.capture.reader import Capture

GAP_FACTOR = 5.0  # an interval this many times the channel's median interval is a gap ...
MIN_GAP = 0.05  # s ... and never shorter than this (reads of one packet come in bursts)
GAPS_LISTED = 5  # the longest, per channel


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
    """The report ``navhil info`` prints, as a dict (times in s on the capture clock). ``path`` is a
    capture or a split drive's parts (a folder or a glob), read as one; ``parts`` lists the files."""
    with Capture(path) as c:
        topics = c.topics()
        times = c.times(topics)  # every topic: every chunk is opened, so all of the damage is found here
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
        decoders: dict[str, Any] = {}
        undecoded = []  # raw channels of devices this version has no decoder for: kept, listed as such
        for d in c.raw_devices():
            try:
                decoders[d] = c.decoder_stats(d)
            except registry.UnknownDevice:
                undecoded.append(d)
        gps_time = None
        if "/time/gps" in topics:
            tail = deque(c.decoded("/time/gps"), maxlen=1)  # the latest estimate
            gps_time = tail[0][1] if tail and isinstance(tail[0][1], dict) else None
        damage = c.damage()
        t0 = min(starts) if starts else 0.0
        t1 = max(ends) if ends else 0.0
        return {
            "file": str(path), "parts": [str(p) for p in c.parts], "complete": c.complete,
            "origin_ns": c.origin_ns,
            "start_utc": _utc(c.origin_ns + round(t0 * 1e9)) if starts else None,
            "start": t0, "end": t1, "duration": t1 - t0, "messages": sum(ch["messages"] for ch in channels),
            "source": c.metadata.get("source", ""), "software": c.metadata.get("software", ""),
            "devices": c.devices, "channels": channels, "decoders": decoders, "undecoded": undecoded,
            "damage": damage,
            "gps_time": gps_time, "clock_sync": c.metadata.get("clock_sync"),
        }


def _utc(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
