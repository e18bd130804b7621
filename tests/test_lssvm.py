"""fusion.lssvm: eq. (29) against a dense solve, eq. (30) directly, exact fast k-fold, the CV's pick on data
whose generating parameters are known, and the numba kernels against their numpy twins."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion import _lssvm_kernels as kernels
from fusion.lssvm import LSSVM, cv_mse, fold_blocks, lssvm_solve, warm_up


def standardised(x: np.ndarray) -> np.ndarray:
    return (x - x.mean(axis=0)) / x.std(axis=0)


def gaussian(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    """exp(-||a_i - b_j||^2 / s^2) by broadcasting: independent of the module's kernels."""
    return np.exp(-np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=-1) / s**2)


def dense_eq29(k: np.ndarray, y: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """b and alpha from the whole (N+1) x (N+1) system of eq. (29), one dense solve per output."""
    n = k.shape[0]
    a = np.zeros((n + 1, n + 1))
    a[0, 1:] = 1.0
    a[1:, 0] = 1.0
    a[1:, 1:] = k + np.eye(n) / r
    sol = np.linalg.solve(a, np.vstack([np.zeros((1, y.shape[1])), y]))
    return sol[0], sol[1:]


def random_problem(seed: int, n: int = 40, d: int = 5, m: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(3.0, 2.0, (n, d)) * rng.uniform(0.1, 10.0, d)  # unequal column scales and offsets
    y = np.sin(x[:, :m] / x[:, :m].std(axis=0)) + 0.1 * rng.standard_normal((n, m))
    return x, y


@pytest.mark.parametrize(("r", "s"), [(0.1, 1.0), (10.0, 2.5), (1e4, 6.0)])
def test_training_solves_eq29(r: float, s: float) -> None:
    x, y = random_problem(1)
    model = LSSVM(r, s).fit(x, y)
    b, alpha = dense_eq29(gaussian(standardised(x), standardised(x), s), y, r)
    np.testing.assert_allclose(model.b_, b, rtol=1e-8)
    np.testing.assert_allclose(model.alpha_, alpha, rtol=1e-8, atol=1e-8 * np.abs(alpha).max())
    np.testing.assert_allclose(model.alpha_.sum(axis=0), 0.0, atol=1e-9 * np.abs(alpha).max())  # eq. (26)


def test_prediction_is_eq30() -> None:
    x, y = random_problem(2)
    model = LSSVM(3.0, 2.0).fit(x, y)
    rng = np.random.default_rng(3)
    q = x[:7] + rng.normal(0.0, 0.5, (7, x.shape[1]))
    zq = (q - x.mean(axis=0)) / x.std(axis=0)
    direct = gaussian(zq, standardised(x), 2.0) @ model.alpha_ + model.b_
    np.testing.assert_allclose(model.predict(q), direct, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(model.predict(q[3]), direct[3], rtol=1e-10, atol=1e-12)


def test_fast_kfold_equals_refitting_without_each_fold() -> None:
    x, y = random_problem(4, n=53)
    z = standardised(x)
    d2 = kernels.sq_dists_np(z)
    bandwidths, rs = np.array([0.7, 2.0, 9.0, 70.0]), np.array([1e-2, 1.0, 1e4, 1e6])  # to the grid's corner
    fast = cv_mse(d2, y, bandwidths, rs, 5)
    slow = np.zeros_like(fast)
    rows = np.arange(53)
    for i, s in enumerate(bandwidths):
        for j, r in enumerate(rs):
            for block in fold_blocks(53, 5):
                held = rows[block]
                kept = np.setdiff1d(rows, held)
                b, alpha = lssvm_solve(gaussian(z[kept], z[kept], s), y[kept], r)
                slow[i, j] += np.sum((y[held] - gaussian(z[held], z[kept], s) @ alpha - b) ** 2, axis=0)
    np.testing.assert_allclose(fast, slow / 53, rtol=1e-8)


def test_fold_blocks_are_contiguous_and_cover() -> None:
    blocks = fold_blocks(47, 5)
    assert [(b.start, b.stop) for b in blocks] == [(0, 9), (9, 19), (19, 28), (28, 38), (38, 47)]
    with pytest.raises(ValueError):
        fold_blocks(4, 5)


def gp_draw(x: np.ndarray, s: float, rng: np.random.Generator) -> np.ndarray:
    """One sample of a zero-mean, unit-variance Gaussian process with kernel exp(-d^2 / s^2)."""
    k = gaussian(x, x, s) + 1e-9 * np.eye(x.shape[0])
    return np.linalg.cholesky(k) @ rng.standard_normal(x.shape[0])


def test_cross_validation_picks_the_generating_parameters() -> None:
    """Targets drawn from Gaussian processes with the kernel at s = 1, 1 and 2, plus noise of std 0.1.

    Kernel ridge regression (the LSSVM with its bias) is then the posterior mean when 1/r equals the
    noise variance over the signal variance: r = 1 / 0.1^2 = 100. The grid holds the right point and
    neighbours a factor 2 (bandwidth) or 10 (r) either side; the pick must be the right point exactly,
    and outputs 0 and 1 (same parameters) must share one factorisation.
    """
    rng = np.random.default_rng(0)
    x = standardised(rng.standard_normal((300, 2)))
    y = np.column_stack([gp_draw(x, 1.0, rng), gp_draw(x, 1.0, rng), gp_draw(x, 2.0, rng)])
    y += 0.1 * rng.standard_normal(y.shape)
    model = LSSVM(bandwidth_grid=[0.25, 0.5, 1.0, 2.0, 4.0], r_grid=[1.0, 10.0, 100.0, 1e3, 1e4]).fit(x, y)
    np.testing.assert_array_equal(model.bandwidth_, [1.0, 1.0, 2.0])
    np.testing.assert_array_equal(model.r_, [100.0, 100.0, 100.0])
    groups = [(s, r, cols.tolist()) for s, r, cols in model.groups_]
    assert groups == [(1.0, 100.0, [0, 1]), (2.0, 100.0, [2])]
    assert model.cv_mse_ is not None and model.cv_mse_.shape == (5, 5, 3)
    for col, s in enumerate((1.0, 1.0, 2.0)):
        alone = LSSVM(100.0, s).fit(x, y[:, col])
        together = model.predict(x[:20])[:, col]
        np.testing.assert_allclose(together, alone.predict(x[:20]), rtol=1e-9, atol=1e-12)


def test_default_grid_scales_with_feature_width() -> None:
    x, y = random_problem(5, n=30, d=12)
    model = LSSVM(r=1.0).fit(x, y)
    np.testing.assert_allclose(model.bandwidth_grid_, np.sqrt(12) * np.logspace(-1, 1.5, 11))
    np.testing.assert_array_equal(model.r_grid_, [1.0])
    assert model.bandwidth_[0] in model.bandwidth_grid_


def test_shapes_follow_targets_and_queries() -> None:
    x, y = random_problem(6, n=25, d=4)
    one = LSSVM(1.0, 2.0).fit(x, y[:, 0])
    three = LSSVM(1.0, 2.0).fit(x, y)
    assert one.predict(x).shape == (25,)
    assert one.predict(x[0]).shape == ()
    assert three.predict(x).shape == (25, 3)
    assert three.predict(x[0]).shape == (3,)
    np.testing.assert_allclose(one.predict(x), three.predict(x)[:, 0], rtol=1e-12)


@pytest.mark.parametrize(
    ("x", "y"),
    [
        (np.zeros((1, 3)), np.zeros(1)),  # one row
        (np.zeros((5, 3)), np.zeros(4)),  # rows disagree
        (np.zeros(5), np.zeros(5)),  # features not 2-D
        (np.full((5, 2), np.nan), np.zeros(5)),
    ],
)
def test_bad_training_data_is_refused(x: np.ndarray, y: np.ndarray) -> None:
    with pytest.raises(ValueError):
        LSSVM(1.0, 1.0).fit(x, y)


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError):
        LSSVM(r=0.0)
    with pytest.raises(ValueError):
        LSSVM(bandwidth_grid=[1.0, -1.0])
    x, y = random_problem(7, n=4, d=3)
    with pytest.raises(ValueError):
        LSSVM().fit(x, y)  # cross-validation with 5 folds over 4 rows


matrices = st.builds(
    lambda n, d, seed: np.random.default_rng(seed).standard_normal((n, d)),
    st.integers(1, 30),
    st.integers(1, 8),
    st.integers(0, 2**32 - 1),
)


@settings(max_examples=40, deadline=None)
@given(z=matrices)
def test_distance_kernel_matches_twin_and_is_symmetric(z: np.ndarray) -> None:
    d2 = kernels.sq_dists(z)
    np.testing.assert_allclose(d2, kernels.sq_dists_np(z), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(d2, d2.T)
    np.testing.assert_array_equal(np.diag(d2), 0.0)
    k = np.exp(-d2 / 2.0)
    assert np.all((k > 0.0) & (k <= 1.0))


@settings(max_examples=40, deadline=None)
@given(z=matrices, m=st.integers(1, 5), c=st.integers(1, 3), inv_s2=st.floats(1e-3, 10.0))
def test_kernel_sum_matches_twin(z: np.ndarray, m: int, c: int, inv_s2: float) -> None:
    rng = np.random.default_rng(z.shape[0] * 31 + m)
    q = rng.standard_normal((m, z.shape[1]))
    coef = rng.standard_normal((z.shape[0], c))
    fast = kernels.kernel_sum(q, z, coef, inv_s2)
    np.testing.assert_allclose(fast, kernels.kernel_sum_np(q, z, coef, inv_s2), rtol=1e-10, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 40))
def test_fit_is_invariant_to_row_order(seed: int, n: int) -> None:
    x, y = random_problem(seed, n=n, d=3)
    perm = np.random.default_rng(seed + 1).permutation(n)
    q = np.random.default_rng(seed + 2).normal(3.0, 4.0, (5, 3))
    a = LSSVM(5.0, 1.5).fit(x, y).predict(q)
    b = LSSVM(5.0, 1.5).fit(x[perm], y[perm]).predict(q)
    np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)


def test_warm_up_compiles_the_kernels_for_float_arrays() -> None:
    warm_up()
    assert kernels.sq_dists.signatures and kernels.kernel_sum.signatures
