"""fusion.lssvm.lssvm_solve calls LAPACK's Cholesky routines directly: the solution of eq. (29) is scipy's
cho_factor / cho_solve one to the bit, at every size and setting a retrain uses, and a matrix that is not
positive definite is refused as scipy refuses it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import LinAlgError, cho_factor, cho_solve

from fusion.lssvm import Prepared, lssvm_solve


def _by_scipy(k: np.ndarray, y: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    h = k + np.eye(k.shape[0]) / r
    sol = cho_solve(cho_factor(h, lower=True, check_finite=False), np.column_stack([np.ones(k.shape[0]), y]),
                    check_finite=False)
    eta, nu = sol[:, 0], sol[:, 1:]
    b = nu.sum(axis=0) / eta.sum()
    return b, nu - np.outer(eta, b)


@pytest.mark.parametrize("n", [2, 45, 135, 180])
def test_the_solution_is_scipys_to_the_bit(n):
    rng = np.random.default_rng(n)
    rows = Prepared(rng.standard_normal((n, 57)) * rng.uniform(0.1, 10.0, 57))
    y = rng.standard_normal((n, 3)) * 20.0
    for r in (0.1, 1.0, 10.0, 100.0):
        for f in (1.0, 3.0, 10.0):
            k = rows.kernel(f * math.sqrt(57.0))
            b, alpha = lssvm_solve(k, y, r)
            want_b, want_alpha = _by_scipy(k, y, r)
            assert b.tobytes() == want_b.tobytes() and alpha.tobytes() == want_alpha.tobytes()
            assert not k.flags.writeable  # the shared kernel matrix is left as it was


def test_a_matrix_that_is_not_positive_definite_is_refused():
    k = -10.0 * np.eye(4)
    with pytest.raises(LinAlgError):
        _by_scipy(k, np.ones((4, 3)), 1.0)
    with pytest.raises(LinAlgError):
        lssvm_solve(k, np.ones((4, 3)), 1.0)
