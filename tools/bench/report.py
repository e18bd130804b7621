"""A run's verdict: one report (``build``) shown as a table, as JSON, as JUnit XML for a CI pipeline
(a test case per check, one more for the run itself), and as a PNG of each check's latency over the run
with the fault spans shaded (matplotlib, Agg: files only)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tools.bench.checks import NO_FRAMES, Result, lateness, run_span
from tools.bench.run import Outcome, fault_span
from tools.capture.atomic import replacing
from tools.errors import UserError


def build(outcome: Outcome, results: Sequence[Result]) -> dict[str, Any]:
    t0, end = run_span(outcome)
    faults = []
    for f in outcome.prepared.faults:
        a, b = fault_span(outcome, f)
        faults.append({**f.as_dict(), "run_start": round(a - t0, 6), "run_end": round(b - t0, 6)})
    finished = not outcome.notes and outcome.t0 is not None
    damage = {"damage": outcome.prepared.damage} if outcome.prepared.damage else {}
    return {**damage, "passed": finished and all(r.passed for r in results), "finished": finished,
            "interrupted": outcome.interrupted, "problems": list(outcome.notes),
            "seconds": round(end - t0, 3) if outcome.t0 is not None else 0.0, "speed": outcome.speed,
            "ports": dict(outcome.ports), "sent": lateness(outcome), "faults": faults,
            "outputs": {n: len(v) for n, v in outcome.outputs.items()}, "unit_exit": outcome.unit_exit,
            "checks": [r.row for r in results]}


def _ms(v: float | None) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"


def table(report: Mapping[str, Any]) -> str:
    lines = ["port        sent  answers  late p50/p99/max us"]
    for name, s in report["sent"].items():
        late = s["late_us"]
        lines.append(f"{name:<10}{s['sent']:>6}  {s['replies']:>7}  "
                     f"{_ms(late['p50'])}/{_ms(late['p99'])}/{_ms(late['max'])}")
    for f in report["faults"]:
        lines.append(f"fault {f['kind']} on {f['device']}: from {f['start']:g} s for "
                     f"{f['duration']:g} s")
    if any("record" not in c for c in report["checks"]):
        lines.append("check                     n     rate Hz  gap ms   latency p50/p99/max ms  lost  "
                     "verdict")
    for c in report["checks"]:
        if "record" in c:
            verdict = "ok" if c["passed"] else "FAILED: " + "; ".join(c["failures"])
            lines.append(f"{c['name']:<22}the unit's record {c['record']}: {verdict}")
            lines += ["  " + line for line in record_table(c["devices"]).splitlines()] if c["devices"] else []
            continue
        lat = c.get("latency_ms", {})
        latency = f"{_ms(lat.get('p50'))}/{_ms(lat.get('p99'))}/{_ms(lat.get('max'))}" if lat else "-"
        lost = str(c["lost"]) if "lost" in c else "-"
        verdict = "ok" if c["passed"] else "FAILED: " + "; ".join(c["failures"])
        if c.get("distance_m", {}).get("max") is not None:
            verdict += f" (farthest from its fix {c['distance_m']['max']:.2f} m)"
        lines.append(f"{c['name']:<22}{c['count']:>6}  {_ms(c['rate_hz']):>8}  {_ms(c['max_gap_ms']):>7}  "
                     f"{latency:>22}  {lost:>4}  {verdict}")
    for p in report["problems"]:
        lines.append(f"run: {p}")
    lines.append("replay: " + ("OK" if report["passed"] else "FAILED"))
    return "\n".join(lines)


def record_table(devices: Mapping[str, Any]) -> str:
    """A ``record`` check's devices (``hil.timing.table``), a device that sent no frame noted on its line
    (its counts do not show that failure)."""
    from hil import timing

    lines = timing.table({"devices": devices}).splitlines()
    for k, d in enumerate(devices.values(), start=1):
        if not d["sent"]:
            lines[k] += f"  FAILED: {NO_FRAMES}"
    return "\n".join(lines)


def junit(report: Mapping[str, Any], path: Path) -> Path:
    """JUnit XML: a suite ``navhil replay`` with a case for the run and one per check."""
    cases = [("run", [] if report["finished"] else list(report["problems"]) or ["the run did not finish"],
              report["seconds"])]
    cases += [(c["name"], c["failures"], c["seconds"]) for c in report["checks"]]
    suite = ET.Element("testsuite", name="navhil replay", tests=str(len(cases)),
                       failures=str(sum(1 for _, f, _ in cases if f)), errors="0",
                       time=f"{report['seconds']:.3f}")
    for name, failures, seconds in cases:
        case = ET.SubElement(suite, "testcase", classname="navhil.replay", name=name, time=f"{seconds:.3f}")
        if failures:
            fail = ET.SubElement(case, "failure", message=failures[0])
            fail.text = "\n".join(failures)
    root = ET.Element("testsuites")
    root.append(suite)
    try:
        with replacing(path) as part:
            ET.ElementTree(root).write(part, encoding="utf-8", xml_declaration=True)
    except OSError as e:
        raise UserError(f"cannot write {path}: {e.strerror}") from None
    return path


def png(report: Mapping[str, Any], results: Sequence[Result], path: Path) -> Path | None:
    """Each check's latency (ms) against the run's time, fault spans shaded; None when no check has a
    latency to draw or matplotlib is not installed."""
    series = [r for r in results if len(r.latency_ms)]
    if not series:
        return None
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10, 4.5))
    try:
        for r in series:
            ax.plot(r.latency_t, r.latency_ms, ".", markersize=2, label=r.check.name)
        for k, f in enumerate(report["faults"]):
            ax.axvspan(f["run_start"], f["run_end"], color="tab:red", alpha=0.15,
                       label="faults" if k == 0 else None)
            ax.text(f["run_start"], 1.0, f["kind"], transform=ax.get_xaxis_transform(), fontsize=7,
                    va="top")
        ax.set_xlabel("s from the run's start")
        ax.set_ylabel("latency ms")
        ax.set_title("unit latency from its stimulus")
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
        with replacing(path) as part:
            fig.savefig(part, format="png", dpi=100, bbox_inches="tight")
    except OSError as e:
        raise UserError(f"cannot write {path}: {e.strerror}") from None
    finally:
        plt.close(fig)
    return path
