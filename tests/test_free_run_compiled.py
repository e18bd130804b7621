"""The hybrid's prediction mode over a held-out window, compiled (``Bounded.free_run`` of a model that is
one kernel expansion: ``fusion.lssvm.free_run``), gives the numbers of predicting row by row with numpy
(``fusion.hybrid.free_run``), to the bit, for the LSSVM and the RBF network, with bounds that clip and
bounds that do not; a model whose outputs have kernels of their own goes row by row."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion.hybrid import Bounded, free_run
from fusion.lssvm import LSSVM
from fusion.rbf import RBFNetwork

D = 57


def _data(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    scales = 10.0 ** rng.integers(-3, 3, D)  # m/s^2, rad/s, s and m side by side, as the NARX rows mix
    x = rng.standard_normal((n, D)) * scales
    y = np.column_stack([np.sin(x[:, 0] / scales[0]), x[:, 1] / scales[1], rng.standard_normal(n)])
    window = rng.standard_normal((45, D)) * scales
    return x, y * 10.0 ** rng.integers(-2, 2), window


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("learner", ["lssvm", "rbf"])
@pytest.mark.parametrize("clip", [False, True])  # the targets' bounds, and half the predictions' reach
def test_compiled_free_run_equals_the_row_by_row_recursion(seed, learner, clip):
    x, y, window = _data(seed, 40 + 30 * seed)
    s = (1.0, 3.0, 10.0)[seed % 3] * math.sqrt(D)
    model = (LSSVM((0.1, 10.0)[seed % 2], s) if learner == "lssvm" else RBFNetwork(bandwidth=s, ridge=1e-4)
             ).fit(x, y)
    assert model.expansion() is not None
    bound = np.abs(y).max(axis=0)
    if clip:
        bound = 0.5 * np.abs(free_run(Bounded(model, np.full(3, np.inf)), window, 5)).max(axis=0)
    bounded = Bounded(model, bound)
    want = free_run(bounded, window, 5)
    got = bounded.free_run(window, 5)
    assert got.tobytes() == want.tobytes()
    if clip:
        assert np.all(np.abs(got).max(axis=0) == bound)  # every axis was clipped


def test_outputs_with_kernels_of_their_own_go_row_by_row():
    x, y, window = _data(9, 60)
    model = LSSVM(bandwidth=3.0 * math.sqrt(D), r_grid=[0.1, 1e4]).fit(x, y * [1.0, 1e-3, 1e3])
    assert len(model.groups_) > 1 and model.expansion() is None
    bounded = Bounded(model, np.abs(y).max(axis=0) * [1.0, 1e-3, 1e3])
    np.testing.assert_array_equal(bounded.free_run(window, 5), free_run(bounded, window, 5))
