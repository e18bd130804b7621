"""The bench's status line: per port the items sent, the lateness p99 over the run so far and the worst of
the last second, progress; read from ``navhil replay``'s real stderr. The p99 comes from a fixed
log-spaced histogram (bounded memory over any run), which is never below the true figure and at most one
bin (12 %) above it."""

from __future__ import annotations

import math
import random
import re
from pathlib import Path

import pytest

from hil.stimulus import LATE_BINS, LATE_LOW, LATE_PER_DECADE, late_bin, late_quantile
from tests.benchkit import run_with_foreign, s1_packets, scenario, serial_capture

BIN = 10 ** (1 / LATE_PER_DECADE)  # the ratio from a bin's bottom to its top
LINE = re.compile(r"replay: (\d+) s of (\d+) s, (\d+)%: (.*)")
PORT = re.compile(r"(\w+) (\d+) sent, late p99 ([\d.]+|inf) ms \(last 1 s <= ([\d.]+) ms\)")


def exact(values: list[float], q: float) -> float:
    """The ceil(q n)-th smallest."""
    return sorted(values)[max(1, math.ceil(q * len(values) - 1e-9)) - 1]


@pytest.mark.parametrize("seed", range(5))
def test_the_histogram_quantile_is_the_true_one_to_a_bin(seed: int) -> None:
    rng = random.Random(seed)
    values = [rng.lognormvariate(math.log(2e-4), 1.5) for _ in range(rng.randrange(1, 5000))]
    values += [-1e-5] * rng.randrange(0, 50)  # early (a pty write before its time): the bottom bin
    counts = [0] * LATE_BINS
    for v in values:
        counts[late_bin(v)] += 1
    for q in (0.5, 0.99, 1.0):
        true = exact(values, q)
        got = late_quantile(counts, q)
        assert got is not None and max(true, LATE_LOW) <= got <= max(true, LATE_LOW) * BIN * (1 + 1e-9), q
    assert late_quantile([0] * LATE_BINS, 0.99) is None
    assert late_bin(1e6) == LATE_BINS - 1
    assert late_quantile([*counts[:-1], len(values) * 1000], 0.99) == math.inf


def test_the_status_line_shows_p99_sent_and_progress(tmp_path: Path) -> None:
    capture = serial_capture(tmp_path / "c.mcap", scenario(4.0), 6, 4.0)
    rc, rep, err, _ = run_with_foreign(capture, tmp_path, "")
    assert rc == 0, err
    lines = [m for m in map(LINE.fullmatch, err.splitlines()) if m]
    assert len(lines) >= 4, err  # one a second, and the totals at the end
    sent: dict[str, list[int]] = {}
    for m in lines:
        ports = [PORT.fullmatch(p) for p in m.group(4).split("; ")]
        assert sorted(p.group(1) for p in ports if p) == ["imu440", "kvh", "superstar2"], m.group(0)
        assert m.group(4).endswith("received") and int(m.group(2)) == 4, m.group(0)
        for p in ports:
            if p:
                sent.setdefault(p.group(1), []).append(int(p.group(2)))
    for name, counts in sent.items():
        assert counts == sorted(counts) and counts[-1] == rep["sent"][name]["sent"], (name, counts)
    assert sent["imu440"][-1] == s1_packets(capture)
    assert [int(m.group(3)) for m in lines] == sorted(int(m.group(3)) for m in lines)
    last = {p.group(1): p for p in map(PORT.fullmatch, lines[-1].group(4).split("; ")) if p}
    assert int(lines[-1].group(3)) == 100
    for name, p in last.items():
        late = rep["sent"][name]["late_us"]  # the report's figures, from every item's own lateness
        p99 = float(p.group(3)) * 1e3  # us, printed to 0.01 ms: within 5 us of the histogram's figure
        assert max(late["p50"], 0.0) / BIN - 5 <= p99 <= max(late["max"], 1.0) * BIN + 10, (name, p99, late)
