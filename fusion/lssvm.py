"""LSSVM regression with the Gaussian (RBF) kernel: the paper's section 5.2, eqs. (29)-(30).

Kernel: K(a, b) = exp(-||a - b||^2 / s^2), the paper's bandwidth convention (s, not 2 sigma^2).

Features are standardised before the kernel sees them: each column minus its training mean, divided by its
training standard deviation (population, ddof 0; a constant column is divided by 1). The NARX inputs mix
m/s^2, rad/s, seconds and metres, and without this the widest column alone would set every distance. So the
bandwidth ``s`` is in standardised units; ``predict`` applies the training mean and scale.

Training solves eq. (29),

    [ 0   1^T         ] [ b     ]   [ 0 ]
    [ 1   K + I / r   ] [ alpha ] = [ y ],

by the standard reduction: H = K + I/r is symmetric positive definite, so one Cholesky factorisation of H
solves H eta = 1 and H nu = y (all outputs at once); then b = 1^T nu / 1^T eta and alpha = nu - b eta.
Prediction is eq. (30): f(x) = sum_i alpha_i K(x, x_i) + b.

``y`` of shape (N,) fits one model, (N, m) fits m (east, north, up for the NARX target). Each output has its
own r and s; outputs whose parameters are equal share one kernel matrix and one factorisation.

Parameters left as None are chosen by k-fold cross-validation (default 5 folds, contiguous blocks of rows
in the given order, so that for time-ordered rows a fold is a stretch of time the others do not see). The
grid is the product of ``r_grid`` and ``bandwidth_grid``; the pick minimises the mean squared held-out
error, per output. The held-out errors are exact (equal to refitting without the fold) but need no
refit: with K = V diag(l) V^T, one eigendecomposition per bandwidth gives H^-1 for every r, hence the
inverse C of the whole eq. (29) matrix, and the residuals of fold S are C_SS^-1 alpha_S (An, Liu and
Venkatesh, "Fast cross-validation algorithms for least squares support vector machine and kernel ridge
regression", Pattern Recognition 40, 2007).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import NamedTuple, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import LinAlgError, eigh
from scipy.linalg import lapack as _lapack

from fusion import _lssvm_kernels as _k

FOLDS = 5
R_GRID = np.logspace(-2.0, 6.0, 17)  # regularisation constant r of eq. (23), half-decade steps
BANDWIDTH_FACTORS = np.logspace(-1.0, 1.5, 11)  # s / sqrt(d) for d standardised features, quarter decades
# Two standardised rows lie sqrt(2 d) apart on average, so s = sqrt(d) puts the grid's middle where the
# kernel neither sees every pair as identical (s >> sqrt(d)) nor as unrelated (s << sqrt(d)). The grid
# reaches further up than down: with large s and r the LSSVM tends to a smooth, nearly polynomial model,
# which NARX data with strong linear lag dynamics pick (on such data a grid ending at 10 sqrt(d), 1e4 had
# the pick on its edge).


@dataclass(frozen=True)
class Standardizer:
    """Column mean and scale of training features; ``apply`` maps rows to standardised units."""

    mean: NDArray[np.float64]
    scale: NDArray[np.float64]

    @classmethod
    def fit(cls, x: NDArray[np.float64]) -> Standardizer:
        scale = x.std(axis=0)
        scale[scale == 0.0] = 1.0  # a constant column carries no distance; keep it at zero, not NaN
        return cls(x.mean(axis=0), scale)

    def apply(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return (x - self.mean) / self.scale


def as_features(x: ArrayLike) -> NDArray[np.float64]:
    """Training rows as a finite float (N, d) array; raises ValueError otherwise."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] < 2 or a.shape[1] < 1:
        raise ValueError(f"expected features of shape (N >= 2, d >= 1), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("features must be finite")
    return np.ascontiguousarray(a)


def as_targets(y: ArrayLike, n: int) -> NDArray[np.float64]:
    """Targets as a finite (n, m) array (a 1-D y becomes one column); raises ValueError otherwise."""
    a = np.asarray(y, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != n or a.shape[1] < 1:
        raise ValueError(f"expected targets of shape ({n},) or ({n}, m), got {np.shape(y)}")
    if not np.all(np.isfinite(a)):
        raise ValueError("targets must be finite")
    return a


def as_queries(x: ArrayLike, d: int) -> tuple[NDArray[np.float64], bool]:
    """Query rows as a (M, d) array and whether a single (d,) row was given."""
    a = np.asarray(x, dtype=np.float64)
    single = a.ndim == 1
    if single:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != d:
        raise ValueError(f"expected queries of shape ({d},) or (M, {d}), got {np.shape(x)}")
    return np.ascontiguousarray(a), single


def shaped(out: NDArray[np.float64], single: bool, one_output: bool) -> NDArray[np.float64]:
    """Predictions (M, m) reshaped to the caller's query and target shapes."""
    if one_output:
        out = out[:, 0]
    return out[0] if single else out


def lssvm_solve(k: NDArray[np.float64], y: NDArray[np.float64], r: float) -> tuple[NDArray, NDArray]:
    """b (m,) and alpha (N, m) of eq. (29) for kernel matrix ``k`` (N x N), targets ``y`` (N x m), r > 0."""
    n = k.shape[0]
    h = k.copy()
    h.flat[:: n + 1] += 1.0 / r  # K + I / r: K's entries are exp(...) >= 0, so adding the zeros changed none
    # LAPACK's potrf and potrs as scipy's cho_factor and cho_solve call them, without their checks and
    # wrappers: a retrain makes a few dozen of these small solves
    c, info = _lapack.dpotrf(h, lower=1, clean=0)
    if info > 0:
        raise LinAlgError(f"{info}-th leading minor of the array is not positive definite")
    sol, info = _lapack.dpotrs(c, np.column_stack([np.ones(n), y]), lower=1)
    if info != 0:
        raise ValueError(f"illegal value in {-info}th argument of internal potrs")
    eta, nu = sol[:, 0], sol[:, 1:]
    b = nu.sum(axis=0) / eta.sum()
    return b, nu - np.outer(eta, b)


def fold_blocks(n: int, folds: int) -> list[slice]:
    """``folds`` contiguous blocks of rows covering 0..n-1, sizes differing by at most one."""
    if not 2 <= folds <= n:
        raise ValueError(f"cross-validation needs 2 <= folds <= rows; got {folds} folds for {n} rows")
    edges = np.linspace(0, n, folds + 1).round().astype(int)
    return [slice(lo, hi) for lo, hi in itertools.pairwise(edges)]


def cv_mse(
    d2: NDArray[np.float64],
    y: NDArray[np.float64],
    bandwidths: NDArray[np.float64],
    rs: NDArray[np.float64],
    folds: int,
) -> NDArray[np.float64]:
    """Mean squared k-fold held-out error, shape (bandwidths, rs, outputs), from squared distances ``d2``.

    Exact fast k-fold (module docstring): per bandwidth one eigendecomposition of K; per r the inverse C of
    the eq. (29) matrix restricted to alpha, C = H^-1 - eta eta^T / 1^T eta, and per fold one small solve.
    """
    n = y.shape[0]
    blocks = fold_blocks(n, folds)
    out = np.empty((bandwidths.size, rs.size, y.shape[1]))
    for i, s in enumerate(bandwidths):
        # divide and conquer ("evd"): the fastest LAPACK driver for all eigenvectors at these sizes
        lam, v = eigh(np.exp(-d2 / s**2), driver="evd", check_finite=False)
        lam = np.maximum(lam, 0.0)  # K is positive semi-definite; rounding leaves tiny negatives
        # every r at once, axis 0: a few large BLAS calls instead of many small ones
        dinv = 1.0 / (lam[None, :] + 1.0 / rs[:, None])  # eigenvalues of H^-1, (rs, N)
        eta = (dinv * v.sum(axis=0)) @ v.T  # H^-1 1, (rs, N)
        nu = np.einsum("ij,rj,jm->rim", v, dinv, v.T @ y, optimize=True)  # H^-1 y, (rs, N, m)
        s1 = eta.sum(axis=1)
        alpha = nu - eta[:, :, None] * (nu.sum(axis=1) / s1[:, None])[:, None, :]
        sse = np.zeros((rs.size, y.shape[1]))
        for rows in blocks:
            vs = v[rows]  # a slice: a view, where an index array would copy (6x slower here)
            es = eta[:, rows]
            c = (vs[None] * dinv[:, None, :]) @ vs.T - es[:, :, None] * es[:, None, :] / s1[:, None, None]
            res = np.linalg.solve(c, alpha[:, rows])
            sse += np.sum(res * res, axis=1)
        out[i] = sse / n
    return out


class Expansion(NamedTuple):
    """A trained model that is one Gaussian kernel expansion, f(x) = sum_i coef_i K(z(x), centres_i) +
    bias with z(x) = (x - mean) / scale: an LSSVM whose outputs share one kernel, or an RBF network."""

    mean: NDArray[np.float64]
    scale: NDArray[np.float64]
    centres: NDArray[np.float64]
    coef: NDArray[np.float64]
    inv_s2: float
    bias: NDArray[np.float64]


def free_run(model: Expansion, x: ArrayLike, q: int, low: NDArray[np.float64],
             high: NDArray[np.float64]) -> NDArray[np.float64]:
    """Prediction mode of a three-output NARX ``model`` over one window's rows ``x`` (n, d), compiled:
    each row's first 3 q columns (its inner inputs) replaced by the outputs of the rows before it, newest
    first and zero before the start, and each output clipped to [``low``, ``high``]. (n, 3); the numbers
    of predicting row by row and clipping with numpy (``fusion.hybrid.free_run`` of a ``Bounded``)."""
    if model.coef.shape[1] != 3:
        raise ValueError(f"a NARX model has three outputs; this one has {model.coef.shape[1]}")
    return _k.free_run(np.ascontiguousarray(x, dtype=np.float64), q, model.mean, model.scale, model.centres,
                       model.coef, float(model.inv_s2), model.bias, low, high)


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels of the LSSVM and the RBF network: call at start-up,
    so that the first fit in the live loop does not pay it (about 2 s cold, 0.3 s from the cache)."""
    z = np.zeros((2, 1))
    _k.sq_dists(z)
    _k.kernel_sum(z, z, z, 1.0)
    one = np.zeros(3)
    _k.free_run(np.zeros((2, 4)), 1, np.zeros(4), np.ones(4), np.zeros((2, 4)), np.zeros((2, 3)), 1.0,
                one, one, one)


class Prepared:
    """Training rows as every fit of them needs them: validated, standardised, their squared distances,
    and the kernel matrix of each bandwidth once asked for. Fits of the same rows at other settings (the
    hybrid's candidates) pass one of these to ``LSSVM.fit`` instead of the rows, and compute each of these
    once; each is the very array a fit of the rows would compute."""

    def __init__(self, x: ArrayLike) -> None:
        self.x = as_features(x)
        self.scaler = Standardizer.fit(self.x)
        self.z = np.ascontiguousarray(self.scaler.apply(self.x))
        self.d2 = _k.sq_dists(self.z)
        self._kernels: dict[float, NDArray[np.float64]] = {}

    def kernel(self, s: float) -> NDArray[np.float64]:
        """exp(-d2 / s^2): the kernel matrix at bandwidth ``s`` (read only: fits share it)."""
        k = self._kernels.get(s)
        if k is None:
            k = np.exp(-self.d2 / s**2)
            k.flags.writeable = False
            self._kernels[s] = k
        return k


class LSSVM:
    """LSSVM regressor, RBF kernel, standardised features; r and bandwidth fixed or cross-validated.

    r: regularisation constant of eq. (23) (> 0), or None to cross-validate over ``r_grid``.
    bandwidth: kernel bandwidth s in standardised feature units, or None to cross-validate over
        ``bandwidth_grid`` (default sqrt(d) * BANDWIDTH_FACTORS for d features).
    folds: number of contiguous cross-validation blocks.

    After ``fit``: ``r_`` and ``bandwidth_`` (m,) per output, ``b_`` (m,), ``alpha_`` (N, m), ``cv_mse_``
    (bandwidths, rs, m) or None when nothing was cross-validated, with the grids in ``bandwidth_grid_`` and
    ``r_grid_``; ``groups_``: (bandwidth, r, output columns) per shared kernel factorisation.
    """

    def __init__(
        self,
        r: float | None = None,
        bandwidth: float | None = None,
        *,
        r_grid: ArrayLike = R_GRID,
        bandwidth_grid: ArrayLike | None = None,
        folds: int = FOLDS,
    ) -> None:
        for name, value in (("r", r), ("bandwidth", bandwidth)):
            if value is not None and not value > 0.0:
                raise ValueError(f"{name} must be > 0, got {value}")
        self.r = r
        self.bandwidth = bandwidth
        self.r_grid = np.asarray(r_grid, dtype=np.float64)
        self.bandwidth_grid = None if bandwidth_grid is None else np.asarray(bandwidth_grid, dtype=np.float64)
        self.folds = folds
        for grid in (self.r_grid, self.bandwidth_grid):
            if grid is not None and (grid.ndim != 1 or grid.size == 0 or not np.all(grid > 0.0)):
                raise ValueError("grids must be non-empty 1-D arrays of positive values")

    def fit(self, x: ArrayLike | Prepared, y: ArrayLike) -> Self:
        """Train on rows ``x`` (N, d) (or those rows ``Prepared``) and targets ``y`` (N,) or (N, m);
        returns self."""
        rows = x if isinstance(x, Prepared) else Prepared(x)
        xa = rows.x
        ya = as_targets(y, xa.shape[0])
        self._one_output = np.ndim(y) == 1
        self.scaler_ = rows.scaler
        z = rows.z
        d2 = rows.d2
        m = ya.shape[1]
        bw_grid = (
            np.array([self.bandwidth]) if self.bandwidth is not None
            else self.bandwidth_grid if self.bandwidth_grid is not None
            else np.sqrt(xa.shape[1]) * BANDWIDTH_FACTORS
        )
        r_grid = np.array([self.r]) if self.r is not None else self.r_grid
        self.bandwidth_grid_, self.r_grid_ = bw_grid, r_grid
        if bw_grid.size * r_grid.size > 1:
            self.cv_mse_: NDArray[np.float64] | None = cv_mse(d2, ya, bw_grid, r_grid, self.folds)
            flat = self.cv_mse_.reshape(-1, m).argmin(axis=0)
            i_bw, i_r = np.unravel_index(flat, (bw_grid.size, r_grid.size))
        else:
            self.cv_mse_ = None
            i_bw = i_r = np.zeros(m, dtype=np.intp)
        self.bandwidth_ = bw_grid[i_bw]
        self.r_ = r_grid[i_r]
        self.b_ = np.empty(m)
        self.alpha_ = np.empty((ya.shape[0], m))
        self.groups_: list[tuple[float, float, NDArray[np.intp]]] = []
        # (1 / s^2, output columns, alpha): the columns as a slice where they are a run (one group for all
        # outputs, the usual case), so that a prediction writes them without fancy indexing
        self._groups: list[tuple[float, slice | NDArray[np.intp], NDArray[np.float64]]] = []
        for key in sorted(set(zip(i_bw.tolist(), i_r.tolist(), strict=True))):
            cols = np.flatnonzero((i_bw == key[0]) & (i_r == key[1]))
            s, r = bw_grid[key[0]], r_grid[key[1]]
            b, alpha = lssvm_solve(rows.kernel(s), ya[:, cols], r)
            self.b_[cols] = b
            self.alpha_[:, cols] = alpha
            self.groups_.append((float(s), float(r), cols))
            run = cols.size == cols[-1] - cols[0] + 1
            self._groups.append((1.0 / s**2, slice(cols[0], cols[-1] + 1) if run else cols,
                                 np.ascontiguousarray(alpha)))
        self.z_ = z
        return self

    def expansion(self) -> Expansion | None:
        """The trained model as one kernel expansion, or None when its outputs have kernels of their own."""
        if len(self._groups) != 1:
            return None
        inv_s2, _, alpha = self._groups[0]
        return Expansion(self.scaler_.mean, self.scaler_.scale, self.z_, alpha, inv_s2, self.b_)

    def predict(self, x: ArrayLike) -> NDArray[np.float64]:
        """Eq. (30) at rows ``x`` (M, d) or one row (d,); shape (M, m), (M,), (m,) or () after y's shape."""
        q, single = as_queries(x, self.z_.shape[1])
        zq = np.ascontiguousarray(self.scaler_.apply(q))
        out = np.empty((zq.shape[0], self.b_.size))
        for inv_s2, cols, alpha in self._groups:
            out[:, cols] = _k.kernel_sum(zq, self.z_, alpha, inv_s2)
        return shaped(out + self.b_, single, self._one_output)
