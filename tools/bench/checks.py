"""The plan's checks over a run: the unit's output messages against the stimulus as it was actually sent.

Per check: the output messages of one kind (a J1939 parameter group by name, from the DBC, or ``any``; on
a serial output its decoded frames of one type) in its window (``all``, ``faults``: inside the spans of
the faults (of kind ``fault`` if given), ``clean``: outside them; a window ending with the run takes the
unit's messages up to ``TAIL`` s later, its answers to the last stimuli); their rate (messages / window
seconds) against ``rate_hz`` +- ``rate_tolerance`` (a share), the longest gap between two of them; and
with ``after`` (the stimulus: ``imu440`` every IMU sample, ``superstar2`` every GPS epoch, ``fix`` the
epochs with a fix, ``kvh`` every heading) the latency from each stimulus's first byte on the wire to the
output matched to it.

Matching rule: stimuli and outputs in time order, each stimulus takes the first output not yet taken
that is not earlier than it; an output more than ``match_within`` s after it matches nothing and the
stimulus counts as lost (``lost_max``). So a unit answering every sample is matched one to one even when
it lags by more than a sample period, and a 20 Hz output after 1 Hz fixes gives each fix its first
output. ``within_m``: a matched VP1's position within that many metres of the fix it follows.
``recover_s``: after each fault's end, an output within that many seconds.

A ``record`` check reads the unit's own capture (a navhil capture, its clock the monotonic one as
``navhil log`` writes it) and compares each played device's raw channel with what the bench actually
sent on that port (``hil.timing.compare``: frames in order by content): frames lost, duplicated and
altered (each at most its ``*_max``, 0 unless given), and the arrival-time error of each frame's first
byte against its actual send time (us: p50, p99, max). A device whose sent bytes hold no frame tested
nothing: that fails too.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from drivers.frames import NO_FIX, GpsFrame, HeadingFrame, ImuDeltaFrame, ImuFrame
from tools.bench.plan import Check
from tools.bench.run import Outcome, fault_span, played_reads, sent_frames
from tools.errors import UserError

EARTH_RADIUS = 6_371_000.0  # m: enough for metres between a fix and a position sent from it
TAIL = 0.5  # s after the last stimulus in which a unit's messages still count for its rate and gaps


@dataclass
class Result:
    """One check's figures (``row``: JSON-ready) and its series for the plot."""

    check: Check
    row: dict[str, Any]
    failures: list[str]
    latency_t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # s from the run's start
    latency_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def passed(self) -> bool:
        return not self.failures


def message_name(msg: Any) -> str | None:
    """The J1939 parameter group of a CAN message by the shipped DBC, None when it has none."""
    from drivers.j1939.codec import DB

    if msg.is_error_frame or not msg.is_extended_id:
        return None
    try:
        return DB.get_message_by_frame_id(msg.arbitration_id).name
    except KeyError:
        return None


def kind_of(msg: Any) -> str | None:
    """What a check's ``message`` names: a CAN message's parameter group, a serial output frame's type."""
    if isinstance(msg, can.Message):
        return message_name(msg)
    return type(msg).__name__


def _position(msg: Any) -> tuple[float, float] | None:
    from drivers.j1939.codec import DB

    if isinstance(msg, GpsFrame):  # a serial output's fix (radians)
        if msg.mode in NO_FIX or msg.lat is None or msg.lon is None:
            return None
        return msg.lat, msg.lon

    try:
        v = DB.get_message_by_frame_id(msg.arbitration_id).decode(bytes(msg.data), decode_choices=False)
    except (KeyError, ValueError):
        return None
    lat, lon = v.get("Latitude"), v.get("Longitude")
    if not isinstance(lat, int | float) or not isinstance(lon, int | float) or abs(lat) > 90:
        return None
    return math.radians(lat), math.radians(lon)


def distance(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Metres between two (lat, lon) in radians (haversine)."""
    dlat, dlon = b[0] - a[0], b[1] - a[1]
    h = math.sin(dlat / 2) ** 2 + math.cos(a[0]) * math.cos(b[0]) * math.sin(dlon / 2) ** 2
    return 2 * EARTH_RADIUS * math.asin(min(1.0, math.sqrt(h)))


def stimuli(frames: Mapping[str, Sequence[Any]], after: str) -> list[Any]:
    """The frames ``after`` selects, in time order."""
    if after == "imu440":
        out = [f for f in frames.get("imu440", []) if isinstance(f, ImuFrame | ImuDeltaFrame)]
    elif after == "kvh":
        out = [f for f in frames.get("kvh", []) if isinstance(f, HeadingFrame)]
    else:
        out = [f for f in frames.get("superstar2", []) if isinstance(f, GpsFrame)]
        if after == "fix":
            out = [f for f in out if f.mode not in NO_FIX and f.lat is not None and f.lon is not None]
    return sorted((f for f in out if f.t is not None), key=lambda f: f.t)


def match(stim: Sequence[float], outs: Sequence[float], within: float) -> list[int | None]:
    """For each stimulus time the index of its output (the matching rule above), or None."""
    got: list[int | None] = []
    j = 0
    for s in stim:
        while j < len(outs) and outs[j] < s:
            j += 1
        if j < len(outs) and outs[j] - s <= within:
            got.append(j)
            j += 1
        else:
            got.append(None)
    return got


def _windows(outcome: Outcome, c: Check, run: tuple[float, float]) -> list[tuple[float, float]]:
    spans = sorted(fault_span(outcome, f) for f in outcome.prepared.faults if c.fault in (None, f.kind))
    spans = [(max(a, run[0]), min(b, run[1])) for a, b in spans if b > run[0] and a < run[1]]
    if c.window == "all":
        return [run]
    if c.window == "faults":
        return spans
    out, t = [], run[0]
    for a, b in spans:
        if a > t:
            out.append((t, a))
        t = max(t, b)
    if t < run[1]:
        out.append((t, run[1]))
    return out


def _inside(t: float, windows: Sequence[tuple[float, float]]) -> bool:
    return any(a <= t < b for a, b in windows)


def _pct(v: np.ndarray, q: float) -> float | None:
    return float(np.percentile(v, q)) if len(v) else None


def run_span(outcome: Outcome) -> tuple[float, float]:
    """Monotonic s from the run's start to just after the last item sent (its own stamp included)."""
    t0 = outcome.t0 or 0.0
    last = max((float(p.actual[-1]) for p in outcome.played.values() if len(p.actual)), default=t0)
    return t0, last + 1e-6


def evaluate(outcome: Outcome, checks: Sequence[Check]) -> list[Result]:
    """Every check's result; read while the unit's files are still there (a ``record`` check)."""
    frames = sent_frames(outcome)
    run = run_span(outcome)
    results = []
    for c in checks:
        if c.record is not None:
            results.append(recorded(outcome, c))
            continue
        windows = _windows(outcome, c, run)
        seconds = sum(b - a for a, b in windows)
        outs = [(t, m) for t, m in outcome.outputs.get(c.output, [])
                if c.message == "any" or kind_of(m) == c.message]
        # a unit answers the run's last stimuli after them: the window that ends with the run counts
        # its messages up to TAIL s later (the rate is still over the window's own seconds)
        counted = [(a, b + TAIL if b >= run[1] else b) for a, b in windows]
        in_win = [t for t, _ in outs if _inside(t, counted)]
        row: dict[str, Any] = {"name": c.name, "output": c.output, "message": c.message, "after": c.after,
                               "window": c.window, "seconds": round(seconds, 3), "count": len(in_win)}
        failures: list[str] = []
        rate = len(in_win) / seconds if seconds > 0 else None
        row["rate_hz"] = rate
        gaps = np.diff(in_win) if len(in_win) > 1 else np.array([seconds])
        row["max_gap_ms"] = float(gaps.max()) * 1e3 if len(gaps) else None
        lim = c.limits
        if "rate_hz" in lim:
            want = lim["rate_hz"]
            if rate is None or abs(rate - want) > c.rate_tolerance * want:
                failures.append(f"rate {rate or 0:.2f} Hz, not {want:g} Hz +- {c.rate_tolerance:.0%}")
        if "max_gap_ms" in lim and (row["max_gap_ms"] is None or row["max_gap_ms"] > lim["max_gap_ms"]):
            failures.append(f"a gap of {row['max_gap_ms'] or 0:.1f} ms (at most {lim['max_gap_ms']:g} ms)")
        lat_t = np.zeros(0)
        lat_ms = np.zeros(0)
        if c.after is not None:
            stim = [f for f in stimuli(frames, c.after) if _inside(f.t, windows)]
            out_t = [t for t, _ in outs]
            pairs = match([f.t for f in stim], out_t, c.match_within)
            matched = [(f, j) for f, j in zip(stim, pairs, strict=True) if j is not None]
            lat = np.array([out_t[j] - f.t for f, j in matched]) * 1e3
            lat_t = np.array([f.t - run[0] for f, _ in matched])
            lat_ms = lat
            row["stimuli"] = len(stim)
            row["matched"] = len(matched)
            row["lost"] = len(stim) - len(matched)
            row["latency_ms"] = {"p50": _pct(lat, 50), "p99": _pct(lat, 99),
                                 "max": float(lat.max()) if len(lat) else None}
            if not stim:
                failures.append(f"no {c.after} stimulus in the window: nothing was tested")
            for key, q in (("latency_p50_ms", "p50"), ("latency_p99_ms", "p99"), ("latency_max_ms", "max")):
                v = row["latency_ms"][q]
                if key in lim and (v is None or v > lim[key]):
                    failures.append(f"latency {q} {v or math.nan:.2f} ms (at most {lim[key]:g} ms)")
            if "lost_max" in lim and row["lost"] > lim["lost_max"]:
                failures.append(f"{row['lost']} of {len(stim)} {c.after} without a {c.message} "
                                f"(at most {lim['lost_max']:g})")
            if "within_m" in lim:
                dists = []
                for f, j in matched:
                    pos = _position(outs[j][1])
                    if pos is not None:
                        dists.append(distance((f.lat, f.lon), pos))
                row["distance_m"] = {"max": max(dists) if dists else None, "n": len(dists)}
                if not dists:
                    failures.append(f"no {c.message} with a position to compare")
                elif max(dists) > lim["within_m"]:
                    failures.append(f"a {c.message} {max(dists):.1f} m from its fix (at most "
                                    f"{lim['within_m']:g} m)")
        if c.recover_s is not None:
            late = []
            for f in outcome.prepared.faults:
                if c.fault not in (None, f.kind):
                    continue
                _, end = fault_span(outcome, f)
                if end >= run[1]:
                    continue
                nxt = next((t for t, _ in outs if t >= end), None)
                back = None if nxt is None else nxt - end
                if back is None or back > c.recover_s:
                    late.append(f"{f.kind} at {f.start:g} s: "
                                + ("never" if back is None else f"{back:.2f} s"))
            row["recovered"] = not late
            if late:
                failures.append(f"not back within {c.recover_s:g} s after " + "; ".join(late))
        row["passed"] = not failures
        row["failures"] = failures
        results.append(Result(c, row, failures, lat_t, lat_ms))
    return results


def lateness(outcome: Outcome) -> dict[str, dict[str, Any]]:
    """Per port what the bench sent and how late (first byte against its schedule, us)."""
    out = {}
    for name, p in outcome.played.items():
        late = (p.actual - p.planned) * 1e6 if len(p.actual) else np.zeros(0)
        out[name] = {"sent": len(p.actual), "scheduled": len(outcome.prepared.schedules[name]),
                     "replies": len(p.replies), "commands": len(p.host), "dropped_bytes": p.dropped,
                     "skipped": p.skipped,
                     "late_us": {"p50": _pct(late, 50), "p99": _pct(late, 99),
                                 "max": float(late.max()) if len(late) else None}}
    return out


# -- the unit's own record ---------------------------------------------------------------------------------
NO_FRAMES = "no frames sent: its replayed bytes decode to nothing"
BAD = ("lost", "duplicated", "altered")


def read_record(path: str, devices: Sequence[str]) -> dict[str, list[tuple[float, Any]]]:
    """A capture's raw channels of ``devices``: ``(t, bytes)`` per read, ``(t, can.Message)`` for CAN; a
    folder or a glob of a split drive's parts reads as one."""
    from tools.bench.plan import CAN
    from tools.capture.codecs import can_message_or_none
    from tools.capture.reader import Capture

    def frames(raw: Any) -> list[tuple[float, Any]]:  # text that is no CAN frame: nothing the unit sent
        return [(t, m) for t, x in raw if (m := can_message_or_none(t, x)) is not None]

    with Capture(path) as c:
        return {d: frames(c.raw(d)) if d == CAN else list(c.raw(d)) for d in devices}


def compare(outcome: Outcome, got: Mapping[str, Sequence[tuple[float, Any]]],
            rates: Mapping[str, int]) -> dict[str, Any]:
    """``hil.timing.compare`` of what each port of ``got`` actually sent (the schedule's items and the
    devices' answers, at their send times) with what the unit recorded: ``{"devices": {...}}``."""
    from hil import timing

    sent = played_reads(outcome)
    return timing.compare({d: sent.get(d, []) for d in got}, got, rates)


def problems(device: Mapping[str, Any], limits: Mapping[str, float] | None = None) -> list[str]:
    """What failed for one device of ``compare``'s report: more frames lost, duplicated or altered than
    ``limits`` allow (``lost_max`` ...; none by default), or none sent at all (a channel of bytes no
    decoder recognises tests nothing)."""
    out = [f"{device[k]} {k}" for k in BAD if device[k] > (limits or {}).get(f"{k}_max", 0)]
    if not device["sent"]:
        out.append(NO_FRAMES)
    return out


def failed(report: Mapping[str, Any]) -> bool:
    """Whether any device of ``compare``'s report lost, duplicated or altered a frame, or sent none."""
    return any(problems(d) for d in report["devices"].values())


def recorded(outcome: Outcome, c: Check) -> Result:
    """A ``record`` check: the unit's capture against what was sent, per device played."""
    assert c.record is not None
    path = c.record.format(**outcome.values)
    seconds = run_span(outcome)[1] - run_span(outcome)[0] if outcome.t0 is not None else 0.0
    row: dict[str, Any] = {"name": c.name, "record": path, "seconds": round(seconds, 3), "devices": {}}
    failures: list[str] = []
    if outcome.t0 is None:
        failures.append("the replay never started: nothing to compare")
    else:
        try:
            got = read_record(path, list(outcome.played))
        except UserError as e:
            failures.append(f"cannot read the unit's record: {e}")
        else:
            row["devices"] = compare(outcome, got, outcome.prepared.bauds)["devices"]
    for name, d in row["devices"].items():
        d["problems"] = problems(d, c.limits)
        failures += [f"{name}: {p}" for p in d["problems"]]
    row["count"] = sum(d["received"] for d in row["devices"].values())
    row["passed"] = not failures
    row["failures"] = failures
    return Result(c, row, failures)
