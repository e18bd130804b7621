"""Evaluation core of ``navhil evaluate``: simulated GPS outages and horizontal errors.

Outages are ``length`` s windows given by their start, in seconds from the first frame's time. Inside each
the GPS frames are replaced by no-fix frames (what a receiver sends when it has lost the sky; outages the
recording already has stay as they are); every method then runs over the same frames, and its horizontal
error against the truth (interpolated to the solution times) gives a max and an RMS per outage, plus the
mean of those over the outages (the paper's tables 1-3).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.frames import NO_FIX, Frame, GpsFrame
from fusion import earth
from fusion.navigator import NavConfig, Navigator, run

Array = NDArray[np.float64]


def remove_gps(frames: Iterable[Frame], windows: Sequence[tuple[float, float]]) -> Iterator[Frame]:
    """The frames with every GPS fix inside a window [start, end) (absolute times, s) made a no-fix frame."""
    for f in frames:
        # a capture's frames are all timed (its decoders are fed timed reads)
        if type(f) is GpsFrame and any(a <= f.t < b for a, b in windows):  # type: ignore[operator]
            yield GpsFrame(f.device, f.kind, f.t, mode="none", utc=f.utc, tod=f.tod, week=f.week, tow=f.tow)
        else:
            yield f


def gps_fix_times(frames: Iterable[Frame]) -> Array:
    """Times (s) of the GPS frames that carry a fix."""
    return np.array([f.t for f in frames
                     if type(f) is GpsFrame and f.mode not in NO_FIX and f.lat is not None])


def auto_outages(duration: float, gps_valid_times: Array, length: float = 45.0, n: int = 8,
                 lead: float | None = None, earliest: float = 120.0, max_gap: float = 1.5) -> list[float]:
    """Up to ``n`` outage starts spread over a recording of ``duration`` s, given the times of its valid
    GPS fixes (``gps_fix_times``); all times in s from the recording's start.

    Each outage has ``lead`` s of GPS before it (default two KF2 windows plus 5 s of slack: two full 45 s
    windows for the learning methods) and GPS all through itself (no fix gap over ``max_gap`` s from
    ``lead`` before to its end: a clean outage of its own length), starts no earlier than ``earliest`` s
    and ends within the recording; the lead of one does not overlap the outage before.
    """
    lead = 2.0 * length + 5.0 if lead is None else lead
    fixes = np.sort(np.asarray(gps_valid_times, dtype=float))
    if len(fixes) < 2:
        return []
    # a 1 s grid of admissible starts: GPS without a long gap from s - lead to s + length
    grid = np.arange(math.ceil(max(earliest, fixes[0] + lead)), math.floor(duration - length) + 1.0)
    ok = grid + length <= fixes[-1]
    long_gap = np.flatnonzero(np.diff(fixes) > max_gap)
    for before, after in zip(fixes[long_gap], fixes[long_gap + 1], strict=True):
        ok &= ~((before < grid + length) & (after > grid - lead))
    cand = grid[ok]
    if len(cand) == 0:
        return []
    # even targets over the admissible span; where gaps push outages later and the last ones no longer
    # fit, tighten the spacing (never below one outage plus its lead) and place them again
    spacing = (cand[-1] - cand[0]) / (n - 1) if n > 1 else 0.0
    best: list[float] = []
    while True:
        starts = _place(cand, n, spacing, length + lead)
        if len(starts) > len(best):
            best = starts
        if len(best) == n or spacing <= length + lead:
            return best
        spacing = max(0.95 * spacing, length + lead)


def _place(cand: Array, n: int, spacing: float, gap: float) -> list[float]:
    """Starts from the admissible ``cand``: the first at or after each target, ``gap`` s after the one
    before."""
    starts: list[float] = []
    for i in range(n):
        floor = cand[0] + i * spacing
        if starts:
            floor = max(floor, starts[-1] + gap)
        j = np.searchsorted(cand, floor - 1e-9)
        if j == len(cand):
            break
        starts.append(float(cand[j]))
    return starts


def alignment_time(frames: Iterable[Frame], config: NavConfig | None = None) -> float | None:
    """Time (s, the frames' clock) of the frame at which the navigator aligns on ``frames``, or None when
    it never does. Every method aligns at the same GPS fix (one whose IMU stage delays the samples a
    moment later); before it no method has a solution, so an outage that starts earlier has nothing
    to score."""
    nav = Navigator("kf", config or NavConfig())
    for f in frames:
        nav.step(f)
        if nav.alignment is not None:
            return f.t
    return None


def horizontal_error(solution: Any, truth: np.ndarray, t: ArrayLike | None = None) -> Array:
    """Horizontal distance (m) of each solution (``lat``, ``lon`` rad, ``height`` m: SOLUTION_DTYPE or a dict
    of arrays) from the truth interpolated to its time: ``t`` (s, on the truth's clock), default the
    solution's own ``t``."""
    t = solution["t"] if t is None else np.asarray(t, dtype=float)
    lat = np.interp(t, truth["t"], truth["lat"])
    lon = np.interp(t, truth["t"], truth["lon"])
    h = np.interp(t, truth["t"], truth["height"])
    rm, rn = earth.radii(lat)
    return np.hypot((solution["lat"] - lat) * (rm + h), (solution["lon"] - lon) * (rn + h) * np.cos(lat))


def real_outages(gps_valid_times: Array, length: float = 45.0, lead: float | None = None,
                 max_gap: float = 1.5) -> list[tuple[float, float]]:
    """The recording's own GPS outages as (start, length) in s, each stretched to at least ``length`` s
    as the paper's tests 2 and 3 did; only those with ``lead`` s of unbroken GPS before them (default:
    two KF2 windows and 5 s, as ``auto_outages``), after the outage before has been stretched."""
    lead = 2.0 * length + 5.0 if lead is None else lead
    fixes = np.sort(np.asarray(gps_valid_times, dtype=float))
    out: list[tuple[float, float]] = []
    since = fixes[0] if len(fixes) else 0.0  # start of the current unbroken GPS stretch
    for a, b in itertools.pairwise(fixes):
        if b - a <= max_gap:
            continue
        if a - since >= lead and (not out or a >= out[-1][0] + out[-1][1]):
            out.append((float(a), float(max(length, b - a))))
        since = b
    return out


def evaluate(frames: Sequence[Frame], truth: np.ndarray, outages: Sequence[float],
             methods: Sequence[str] = ("kf",), length: float | Sequence[float] = 45.0,
             config: NavConfig | None = None, keep_solutions: bool = False) -> dict[str, Any]:
    """Run ``methods`` over ``frames`` with GPS removed in each outage (starts in s from the first frame,
    ``length`` s long: one for all, or one per outage); returns {"outages": [{"start", "length",
    "methods": {m: {"max", "rms"}}}], "mean": {m: {"max", "rms"}}} (s and m), the layout of ``navhil
    evaluate --json``. ``truth``: SOLUTION_DTYPE on the frames' clock. ``keep_solutions`` adds
    "solutions": {m: SOLUTION_DTYPE array} (for plots)."""
    t0 = next(f.t for f in frames if f.t is not None)
    # np.isscalar narrows to numpy's scalar union (str too) and not at all when false
    lengths = [float(length)] * len(outages) if np.isscalar(length) else [float(x) for x in length]  # type: ignore[arg-type, union-attr]
    if len(lengths) != len(outages):
        raise ValueError(f"{len(outages)} outages but {len(lengths)} lengths")
    windows = [(t0 + s, t0 + s + n) for s, n in zip(outages, lengths, strict=True)]
    cut = list(remove_gps(frames, windows))
    rows: list[dict[str, Any]] = [{"start": float(s), "length": n, "methods": {}}
                                  for s, n in zip(outages, lengths, strict=True)]
    mean: dict[str, dict[str, float]] = {}
    solutions: dict[str, np.ndarray] = {}
    for m in methods:
        sol = run(m, cut, config or NavConfig())
        if keep_solutions:
            solutions[m] = sol
        err = horizontal_error(sol, truth)
        for row, (a, b) in zip(rows, windows, strict=True):
            e = err[(sol["t"] >= a) & (sol["t"] <= b)]
            row["methods"][m] = ({"max": float(e.max()), "rms": float(np.sqrt(np.mean(e**2)))} if len(e)
                                 else {"max": math.nan, "rms": math.nan})
        mean[m] = {k: float(np.mean([r["methods"][m][k] for r in rows])) if rows else math.nan
                   for k in ("max", "rms")}
    return {"outages": rows, "mean": mean, **({"solutions": solutions} if keep_solutions else {})}

