"""fusion.rbf: the RBF-network baseline fits a smooth function, its weights solve the regularised least
squares they claim, k-means centres are repeatable, and its interface is the LSSVM's."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from fusion.lssvm import LSSVM
from fusion.narx import Regressor
from fusion.rbf import RBFNetwork


def smooth(x: np.ndarray) -> np.ndarray:
    a, b = x[:, 0], x[:, 1]
    return np.column_stack([np.sin(a) * np.cos(b), 0.3 * a * b, np.exp(-(b**2))])


def problem(seed: int, n: int = 300) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2.0, 2.0, (n, 2)) * [1.0, 50.0] + [0.0, 100.0]  # unequal column scales and offsets
    q = rng.uniform(-1.8, 1.8, (200, 2)) * [1.0, 50.0] + [0.0, 100.0]
    unit = np.array([1.0, 50.0])
    return x, smooth((x - [0.0, 100.0]) / unit), q, smooth((q - [0.0, 100.0]) / unit)


@pytest.mark.parametrize(("centres", "bandwidth"), [(40, "cv"), ("points", 0.3)])
def test_fits_a_smooth_function(centres: int | str, bandwidth: float | str) -> None:
    x, y, q, yq = problem(0)
    model = RBFNetwork(centres, bandwidth).fit(x, y)
    rms = np.sqrt(np.mean((model.predict(q) - yq) ** 2, axis=0))
    assert np.all(rms < 0.1 * np.sqrt(np.mean(yq**2, axis=0))), rms  # within 10 % of the signal, per output


def test_weights_solve_the_regularised_least_squares() -> None:
    """Against an independent dense lstsq of [Phi 1] with sqrt(N ridge) I rows under the weights only."""
    x, y, _, _ = problem(1, n=120)
    model = RBFNetwork(15, ridge=1e-3).fit(x, y)
    z = (x - x.mean(axis=0)) / x.std(axis=0)
    phi = np.exp(-np.sum((z[:, None, :] - model.centres_[None]) ** 2, axis=-1) / model.bandwidth_**2)
    k = model.centres_.shape[0]
    data_rows = np.column_stack([phi, np.ones(120)])
    penalty_rows = np.column_stack([np.sqrt(120 * 1e-3) * np.eye(k), np.zeros(k)])
    a = np.vstack([data_rows, penalty_rows])
    sol = np.linalg.lstsq(a, np.vstack([y, np.zeros((k, 3))]), rcond=None)[0]
    np.testing.assert_allclose(model.weights_, sol[:k], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(model.bias_, sol[k], rtol=1e-7, atol=1e-9)


def test_points_without_ridge_interpolate() -> None:
    x, y, _, _ = problem(2, n=40)
    model = RBFNetwork("points", bandwidth=0.5, ridge=0.0).fit(x, y)
    np.testing.assert_allclose(model.predict(x), y, atol=1e-8)


def test_kmeans_centres_are_repeatable_and_seeded() -> None:
    x, y, q, _ = problem(3)
    a, b = RBFNetwork(12, "haykin", seed=4).fit(x, y), RBFNetwork(12, "haykin", seed=4).fit(x, y)
    np.testing.assert_array_equal(a.centres_, b.centres_)
    np.testing.assert_array_equal(a.predict(q), b.predict(q))
    assert not np.array_equal(a.centres_, RBFNetwork(12, "haykin", seed=5).fit(x, y).centres_)
    assert a.centres_.shape == (12, 2)
    assert a.bandwidth_ == pytest.approx(pdist(a.centres_).max() / np.sqrt(12))  # Haykin's rule


def test_cross_validated_bandwidth_is_the_grid_minimum_of_refits() -> None:
    """cv_score_ against refits without each contiguous fold, written out here; the pick is its minimum."""
    x, y, _, _ = problem(8, n=90)
    grid = [0.1, 0.3, 1.0, 3.0]
    model = RBFNetwork(15, bandwidth_grid=grid, ridge=1e-4).fit(x, y)
    z = (x - x.mean(axis=0)) / x.std(axis=0)
    d2 = np.sum((z[:, None, :] - model.centres_[None]) ** 2, axis=-1)
    scores = []
    for s in grid:
        phi = np.exp(-d2 / s**2)
        sse = np.zeros(3)
        for lo, hi in [(0, 18), (18, 36), (36, 54), (54, 72), (72, 90)]:
            kept = np.r_[0:lo, hi:90]
            a = np.column_stack([phi[kept], np.ones(kept.size)])
            pen = np.column_stack([np.sqrt(kept.size * 1e-4) * np.eye(15), np.zeros(15)])
            sol = np.linalg.lstsq(np.vstack([a, pen]), np.vstack([y[kept], np.zeros((15, 3))]), rcond=None)[0]
            sse += np.sum((y[lo:hi] - phi[lo:hi] @ sol[:15] - sol[15]) ** 2, axis=0)
        scores.append(np.sum(sse / 90 / y.var(axis=0)))
    np.testing.assert_allclose(model.cv_score_, scores, rtol=1e-6)
    assert model.bandwidth_ == grid[int(np.argmin(scores))]


def test_cross_validation_beats_haykins_rule_in_several_dimensions() -> None:
    """Eight features, 30 centres: Haykin's width is below the rows' spacing; the CV's generalises."""
    rng = np.random.default_rng(0)
    x = rng.standard_normal((300, 8))
    proj = x @ rng.normal(0.0, 1.0 / np.sqrt(8.0), (8, 3))  # smooth and global: every feature matters
    y = np.sin(proj) + 0.2 * proj**2
    errors = {}
    for rule in ("cv", "haykin"):
        model = RBFNetwork(30, rule).fit(x[:240], y[:240])
        errors[rule] = np.sqrt(np.mean((model.predict(x[240:]) - y[240:]) ** 2))
    assert errors["cv"] < 0.6 * errors["haykin"], errors


@pytest.mark.parametrize("cls", [LSSVM, RBFNetwork])
def test_interface_matches_the_lssvm(cls: type) -> None:
    x, y, q, _ = problem(4, n=60)
    model = cls()
    assert isinstance(model, Regressor)
    assert model.fit(x, y) is model
    assert model.predict(q).shape == (200, 3)
    assert model.predict(q[0]).shape == (3,)
    one = cls().fit(x, y[:, 0])
    assert one.predict(q).shape == (200,)
    assert one.predict(q[0]).shape == ()
    with pytest.raises(ValueError):
        model.predict(np.zeros((4, 3)))
    with pytest.raises(ValueError):
        cls().fit(x, y[:-1])


def test_fit_is_invariant_to_row_order_with_points_as_centres() -> None:
    x, y, q, _ = problem(5, n=80)
    perm = np.random.default_rng(6).permutation(80)
    a = RBFNetwork("points", bandwidth=1.0, ridge=1e-4).fit(x, y).predict(q)
    b = RBFNetwork("points", bandwidth=1.0, ridge=1e-4).fit(x[perm], y[perm]).predict(q)
    np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-9)


def test_bad_parameters_are_refused() -> None:
    bad = ({"centres": 0}, {"centres": "all"}, {"bandwidth": -1.0}, {"bandwidth": None}, {"ridge": -1.0})
    for kwargs in bad:
        with pytest.raises(ValueError):
            RBFNetwork(**kwargs)
