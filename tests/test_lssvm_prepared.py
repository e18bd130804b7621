"""Fits that share their training rows (``fusion.lssvm.Prepared``, the hybrid's candidate scoring) give the
very models fits of the rows give, and the hybrid's recursive prediction feeds back what it predicted."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.hybrid import free_run
from fusion.lssvm import LSSVM, Prepared


def _rows(seed: int, n: int = 60, d: int = 7) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, d)) * np.linspace(0.1, 10.0, d)
    y = np.column_stack([np.sin(x[:, 0]) + 0.1 * x[:, 1], x[:, 2] * x[:, 3] * 0.01, x[:, 4]])
    return x, y


def _same(a: LSSVM, b: LSSVM, queries: np.ndarray) -> None:
    np.testing.assert_array_equal(a.alpha_, b.alpha_)
    np.testing.assert_array_equal(a.b_, b.b_)
    np.testing.assert_array_equal(a.predict(queries), b.predict(queries))
    for q in queries[:5]:
        np.testing.assert_array_equal(a.predict(q), b.predict(q))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fits_from_one_prepared_set_equal_fits_of_the_rows_to_the_bit(seed):
    x, y = _rows(seed)
    rows = Prepared(x)
    before = rows.x.copy(), rows.z.copy(), rows.d2.copy()
    queries = _rows(seed + 100)[0][:20]
    for r in (0.1, 10.0):
        for s in (1.0, 3.0, 10.0):  # each bandwidth's kernel made once, used by both r
            _same(LSSVM(r=r, bandwidth=s).fit(rows, y), LSSVM(r=r, bandwidth=s).fit(x, y), queries)
    for kept, now in zip(before, (rows.x, rows.z, rows.d2), strict=True):
        np.testing.assert_array_equal(kept, now)  # no fit wrote into what the others read


def test_cross_validated_fit_from_prepared_rows_equals_the_plain_one():
    x, y = _rows(5, n=80)
    a = LSSVM().fit(Prepared(x), y[:, 0])
    b = LSSVM().fit(x, y[:, 0])
    np.testing.assert_array_equal(a.cv_mse_, b.cv_mse_)
    assert a.r_ == b.r_ and a.bandwidth_ == b.bandwidth_
    _same(a, b, x[:10])


def test_prepared_rows_refuse_what_a_fit_refuses():
    with pytest.raises(ValueError, match="finite"):
        Prepared(np.array([[0.0, np.nan], [1.0, 2.0]]))
    with pytest.raises(ValueError, match="shape"):
        Prepared(np.zeros(5))


class _Echo:
    """A model that records each input row and predicts a function of it."""

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []

    def predict(self, g: np.ndarray) -> np.ndarray:
        self.seen.append(g.copy())
        return _echo(g)


def _echo(g: np.ndarray) -> np.ndarray:
    return np.array([g.sum(), g[-1] + 1.0, -g[0]])


def test_free_run_feeds_back_its_own_outputs_newest_first_and_zero_before_the_start():
    q = 3
    x = np.arange(8 * (3 * q + 4), dtype=np.float64).reshape(8, -1)
    model = _Echo()
    y = free_run(model, x, q)
    assert len(model.seen) == x.shape[0]
    for k, g in enumerate(model.seen):
        for lag in range(1, q + 1):
            want = y[k - lag] if lag <= k else np.zeros(3)
            np.testing.assert_array_equal(g[3 * (lag - 1) : 3 * lag], want)
        np.testing.assert_array_equal(g[3 * q :], x[k, 3 * q :])  # the exogenous inputs are the row's own
        np.testing.assert_array_equal(y[k], _echo(g))
