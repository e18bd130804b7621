"""navhil's logger as the bench's unit (``navhil hil-test``): the shipped plan ``hil-test.toml`` beside
this module (package data, installed with it; ``docs/plans/hil-test.toml`` links to it), ``navhil log
--no-setup --method none`` on the bench's ptys and slcan end, its capture
compared with what the bench sent (the plan's ``record`` check, ``tools.bench.checks.recorded``).

``replay_into_logger`` plays given schedules (a capture's, or ones a test has made) through that plan
and hands back what the logger recorded.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tools.bench import run as bench
from tools.bench.checks import NO_FRAMES, compare, failed, problems, read_record
from tools.bench.plan import Plan, load
from tools.errors import UserError
from tools.logger.bench import schedules

__all__ = ["NO_FRAMES", "PLAN", "compare", "failed", "finished", "load_plan", "problems",
           "replay_into_logger", "run", "schedules"]

PLAN = Path(__file__).resolve().parent / "hil-test.toml"
SPLIT = ("--split-size", "--split-duration")


def load_plan(extra: Sequence[str] = ()) -> Plan:
    """The hil-test plan; ``extra`` options go to the logger (``--split-duration 300`` records parts:
    the plan then waits for the first part and reads them all as one drive)."""
    if not PLAN.is_file():
        raise UserError(f"the hil-test plan {PLAN} is missing: navhil is installed without its package data")
    plan = load(PLAN)
    if not extra:
        return plan
    assert plan.unit is not None
    unit = dataclasses.replace(plan.unit, command=(*plan.unit.command, *extra))
    checks = plan.checks
    if any(a in SPLIT for a in extra):
        unit = dataclasses.replace(unit, ready="{workdir}/replayed-*.mcap.part")
        checks = tuple(dataclasses.replace(c, record="{workdir}/replayed-*.mcap") for c in checks)
    return dataclasses.replace(plan, unit=unit, checks=checks)


def run(options: bench.Options, prepared: bench.Prepared, workdir: Path) -> bench.Outcome:
    """One bench run of ``prepared`` with the plan's logger on ptys in ``workdir/ports``."""
    options.ports_dir = workdir / "ports"
    return bench.run(options, prepared, workdir, lambda ports: None)


def finished(outcome: bench.Outcome) -> None:
    """Ctrl-C (or a stop signal) during the run goes on as KeyboardInterrupt; a run that did not finish
    is one line (``UserError``)."""
    if outcome.interrupted:
        raise KeyboardInterrupt
    if outcome.notes:
        raise UserError(f"the run did not finish: {'; '.join(outcome.notes)}")


def replay_into_logger(plan: Mapping[str, Sequence[tuple[float, Any]]], rates: Mapping[str, int],
                       speed: float, workdir: Path, extra: Sequence[str] = ()
                       ) -> tuple[bench.Outcome, dict[str, list[tuple[float, Any]]], str]:
    """Replay ``plan`` (device -> schedule, as ``schedules`` gives) at ``speed`` into the logger (given
    ``extra`` options too); returns the bench's outcome, what the logger recorded per device (its
    capture's raw channels, ``(t, bytes)`` or ``(t, can.Message)`` on the monotonic clock, the bench's)
    and the logger's stderr. A run that did not finish is one line (``UserError``)."""
    first = min(s[0][0] for s in plan.values())
    last = max(s[-1][0] for s in plan.values())
    prepared = bench.Prepared({d: list(s) for d, s in plan.items()}, dict(rates), first, (first, last), [])
    options = bench.Options(capture=workdir, speed=speed, plan=load_plan(extra))
    outcome = run(options, prepared, workdir)
    text = (workdir / "unit-stderr.txt").read_text(errors="replace") if (workdir / "unit-stderr.txt"
                                                                           ).exists() else ""
    finished(outcome)
    (check,) = options.plan.checks
    assert check.record is not None
    return outcome, read_record(check.record.format(**outcome.values), list(outcome.played)), text
