"""IMU samples reach the INS in blocks on the batch path (the frames between two aiding frames) and one at
a time on the live path; both go through the one grouping kernel, so the epochs and the solutions must
not depend on how the samples were cut."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

from drivers.frames import ImuFrame, to_array
from firmware_sim.compass_model import compass_headings
from firmware_sim.errors import imu_output
from firmware_sim.gps_model import gps_fixes
from firmware_sim.trajectory import generate
from fusion.ins import EpochBuffer
from fusion.navigator import NavConfig, Navigator, frames_from_arrays, run


def _samples(steps: list[tuple[int, float]]) -> np.ndarray:
    """Rows t, accel, gyro: a first sample at 0, then one per step of ``periods`` (10 ms) with ``jitter``
    periods of stamp error; the values are distinct so that a row put in the wrong epoch shows."""
    ticks = np.cumsum([0] + [p for p, _ in steps])
    t = (ticks + np.array([0.0] + [j for _, j in steps])) / 100.0
    k = np.arange(len(t), dtype=float)
    return np.column_stack([t, 0.1 * k, -0.2 * k, -9.8 + 1e-3 * k, 1e-4 * k, 2e-4 * k, -3e-4 * k])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 4), st.floats(-0.24, 0.24)), min_size=1, max_size=120),
       st.lists(st.integers(1, 17), min_size=1, max_size=40))
def test_a_block_gives_the_epochs_of_its_samples_one_by_one(steps, cuts):
    rows = _samples(steps)
    one = EpochBuffer(100.0, 5)
    single = []
    for r in rows:
        out = one.add(r[0], r[1:4], r[4:7])
        if out is not None:
            single.append((float(r[0]), out))
    blocks = EpochBuffer(100.0, 5)
    blocked = []
    i, c = 0, 0
    while i < len(rows):  # cut the rows into blocks of the drawn lengths, round and round
        n = cuts[c % len(cuts)]
        blocked.extend(blocks.add_rows(rows[i:i + n]))
        i, c = i + n, c + 1
    assert len(blocked) == len(single)
    for (ta, a), (tb, b) in zip(single, blocked, strict=True):
        assert ta == tb
        assert_array_equal(a, b)
    assert (blocks.missing, blocks.gaps, blocks.t_last) == (one.missing, one.gaps, one.t_last)
    assert blocks.missing == sum(p - 1 for p, _ in steps)
    assert_array_equal(blocks.first, rows[0, 1:7])


def test_run_and_step_agree_with_lost_samples_and_an_outage():
    # the batch path's blocks and the live path's single frames, over a drive whose IMU loses samples
    # (epochs stretched) and whose GPS drops out for 40 s (compass-only blocks, an outage window)
    truth = generate("urban-ring")
    n = int(np.searchsorted(truth.t, 200.0))
    keep = np.ones(len(truth.t), bool)
    keep[n:] = False
    keep[np.arange(1500, n, 37)] = False  # one sample in 37 lost
    imu = imu_output(truth, seed=2).to_array()[keep]
    gps = gps_fixes(truth, seed=2).to_array()
    gps = gps[(gps["t"] < 200.0) & ((gps["t"] < 120.0) | (gps["t"] >= 160.0))]
    hd = compass_headings(truth, seed=2).to_array()
    hd = hd[hd["t"] < 200.0]
    frames = list(frames_from_arrays(imu, gps, hd))
    config = NavConfig(declination=truth.scenario.start.declination)
    nav = Navigator("kf", config)
    live = []
    for f in frames:
        live.extend(nav.step(f))
    live.extend(nav.finish())
    batch = run("kf", frames, config)
    assert len(batch) > 20 * 150
    assert_array_equal(to_array(live, type(live[0])), batch)
    assert nav._buffer.gaps > 100 and nav.outage is False
    assert {s.aiding for s in live} >= {"gps", "compass", "none"}
    assert math.isfinite(batch["lat"][-1])
    assert sum(type(f) is ImuFrame for f in frames) == keep.sum()
