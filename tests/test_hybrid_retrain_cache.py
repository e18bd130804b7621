"""fusion.hybrid.select keeps what it made of each set of windows in the TrainingSet, so that the retrain
after a window ends does not fit again what the last retrain fitted: the models and choices are those of
a retrain from scratch on the same windows, to the bit, window after window, for both learners."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.hybrid import CANDIDATES, TrainingSet, select
from fusion.narx import NarxLayout, training_rows


def _window(rng: np.random.Generator, n: int = 45) -> tuple[np.ndarray, np.ndarray]:
    imu = rng.standard_normal((n, 6)) * 0.3
    tau = np.arange(n, dtype=float)
    y = np.column_stack([0.004 * tau**2 * (1 + imu[:, 0]), 0.002 * tau**2 * (1 + rng.normal(0, 0.3)),
                         0.01 * tau]) + rng.normal(0.0, 0.05, (n, 3))
    return training_rows(NarxLayout(), y, imu, tau), y


@pytest.mark.parametrize("learner", ["lssvm", "rbf"])
@pytest.mark.parametrize("guard", [0.5, None])
def test_each_retrain_equals_a_retrain_from_scratch_on_the_same_windows(learner, guard):
    rng = np.random.default_rng(7)
    windows = [_window(rng) for _ in range(7)]
    probe = _window(rng)[0]
    running = TrainingSet(keep=4)
    picked = 0
    for k, (x, y) in enumerate(windows):
        running.add(x, y)
        fresh = TrainingSet(keep=4)
        for xw, yw in windows[max(0, k - 3) : k + 1]:
            fresh.add(xw, yw)
        got, got_opts = select(running, learner, CANDIDATES[learner], 5, guard)
        want, want_opts = select(fresh, learner, CANDIDATES[learner], 5, guard)
        assert got_opts == want_opts
        assert (got is None) == (want is None)
        if got is not None:
            picked += 1
            assert got.bound.tobytes() == want.bound.tobytes()
            assert got.free_run(probe, 5).tobytes() == want.free_run(probe, 5).tobytes()
    assert picked >= 3  # the comparison saw models, not only refusals


def test_the_fits_held_out_for_the_oldest_window_serve_the_newest_at_the_next_retrain():
    rng = np.random.default_rng(3)
    ts = TrainingSet(keep=4)
    for _ in range(4):
        ts.add(*_window(rng))
    opts = CANDIDATES["lssvm"][4]
    others = tuple(ts.ids)[1:]  # held out for the oldest window: every window but it
    kept = ts.fitted("lssvm", others).model(opts)
    ts.add(*_window(rng))  # the oldest drops out; those windows are now held out for the newest
    assert tuple(ts.ids)[:-1] == others
    assert ts.fitted("lssvm", others).model(opts) is kept
    with pytest.raises(ValueError):  # a window that dropped out is not held any more
        ts.fitted("lssvm", (0, *others[:2]))
