"""Gaussian RBF network: the learning baseline of the paper's RBF/KF method (section 6.3), same interface
as ``fusion.lssvm.LSSVM``.

f(x) = sum_j w_j exp(-||z - c_j||^2 / s^2) + w_0, with z the standardised features (``Standardizer``: training
mean and scale, as for the LSSVM) and the same bandwidth convention as the LSSVM's kernel.

- Centres c_j: k-means of the standardised training rows (``scipy.cluster.vq.kmeans2``, k-means++ start,
  fixed seed, so a fit is repeatable), or every training row (``centres="points"``, or k >= N).
- Bandwidth s: given; or ``"cv"`` (default): k-fold cross-validation (contiguous blocks, as the LSSVM's)
  over ``bandwidth_grid`` (default sqrt(d) * ``fusion.lssvm.BANDWIDTH_FACTORS``), one s for all outputs
  (they share the hidden layer) minimising the sum over outputs of held-out MSE / output variance, with
  the centres fixed; or ``"haykin"``: Haykin's rule for Gaussian RBF networks, sigma = d_max / sqrt(2 k)
  in exp(-d^2 / (2 sigma^2)), i.e. s = d_max / sqrt(k) here, d_max the largest distance between centres.
  Haykin's rule is the classic choice, but for the 57 NARX features it gives s of about 3 where two rows
  lie about 10 apart, so every row sees almost no centre and the network generalises badly; hence "cv".
- Output weights: regularised least squares, min (1/N) ||y - Phi w - w_0||^2 + ridge ||w||^2 with the
  bias w_0 not penalised (solved on centred Phi and y), one solve for all outputs.
"""

from __future__ import annotations

from typing import Literal, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.cluster.vq import kmeans2
from scipy.linalg import solve
from scipy.spatial.distance import cdist, pdist

from fusion import _lssvm_kernels as _k
from fusion.lssvm import (
    BANDWIDTH_FACTORS,
    FOLDS,
    Expansion,
    Standardizer,
    as_features,
    as_queries,
    as_targets,
    fold_blocks,
    shaped,
)

CENTRES = 20
RIDGE = 1e-6


def output_weights(phi: NDArray[np.float64], y: NDArray[np.float64], ridge: float) -> tuple[NDArray, NDArray]:
    """Weights (k, m) and bias (m,) of min (1/N) ||y - phi w - w_0||^2 + ridge ||w||^2 (bias unpenalised)."""
    phi_mean, y_mean = phi.mean(axis=0), y.mean(axis=0)
    pc, yc = phi - phi_mean, y - y_mean
    if ridge > 0.0:
        gram = pc.T @ pc + phi.shape[0] * ridge * np.eye(phi.shape[1])
        w = solve(gram, pc.T @ yc, assume_a="pos")
    else:  # lstsq: centred columns of phi can be exactly dependent
        w = np.linalg.lstsq(pc, yc)[0]
    return w, y_mean - phi_mean @ w


class RBFNetwork:
    """Gaussian RBF network regressor.

    centres: number k of k-means centres, or "points" for one centre per training row.
    bandwidth: s in standardised feature units, "cv" or "haykin" (module docstring).
    bandwidth_grid: the "cv" candidates (absolute, standardised units); default sqrt(d) * BANDWIDTH_FACTORS.
    ridge: penalty on the output weights, per training row (>= 0).
    folds: number of contiguous cross-validation blocks for "cv".
    seed: seed of the k-means start.

    After ``fit``: ``centres_`` (k, d) standardised, ``bandwidth_``, ``weights_`` (k, m), ``bias_`` (m,);
    with "cv" also ``bandwidth_grid_`` and ``cv_score_`` (grid,), the sum of held-out MSE / variance.
    """

    def __init__(
        self,
        centres: int | Literal["points"] = CENTRES,
        bandwidth: float | Literal["cv", "haykin"] = "cv",
        *,
        bandwidth_grid: ArrayLike | None = None,
        ridge: float = RIDGE,
        folds: int = FOLDS,
        seed: int = 0,
    ) -> None:
        if centres != "points" and not (isinstance(centres, int) and centres >= 1):
            raise ValueError(f"centres must be a count >= 1 or 'points', got {centres!r}")
        if bandwidth not in ("cv", "haykin") and not (isinstance(bandwidth, float | int) and bandwidth > 0.0):
            raise ValueError(f"bandwidth must be > 0, 'cv' or 'haykin'; got {bandwidth!r}")
        if not ridge >= 0.0:
            raise ValueError(f"ridge must be >= 0, got {ridge}")
        self.centres = centres
        self.bandwidth = bandwidth
        self.bandwidth_grid = None if bandwidth_grid is None else np.asarray(bandwidth_grid, dtype=np.float64)
        self.ridge = ridge
        self.folds = folds
        self.seed = seed

    def fit(self, x: ArrayLike, y: ArrayLike) -> Self:
        """Train on rows ``x`` (N, d) and targets ``y`` (N,) or (N, m); returns self."""
        xa = as_features(x)
        ya = as_targets(y, xa.shape[0])
        self._one_output = np.ndim(y) == 1
        self.scaler_ = Standardizer.fit(xa)
        z = self.scaler_.apply(xa)
        if self.centres == "points" or self.centres >= z.shape[0]:
            c = z.copy()
        else:
            c, _ = kmeans2(z, self.centres, minit="++", rng=np.random.default_rng(self.seed))
        self.centres_ = np.ascontiguousarray(c)
        d2 = cdist(z, c, "sqeuclidean")
        if self.bandwidth == "cv":
            grid = self.bandwidth_grid
            if grid is None:
                grid = np.sqrt(z.shape[1]) * BANDWIDTH_FACTORS
            self.bandwidth_grid_ = grid
            self.cv_score_ = np.array([self._cv_score(np.exp(-d2 / s**2), ya) for s in grid])
            self.bandwidth_ = float(grid[np.argmin(self.cv_score_)])
        elif self.bandwidth == "haykin":
            d_max = float(pdist(c).max()) if c.shape[0] > 1 else 0.0
            self.bandwidth_ = d_max / np.sqrt(c.shape[0]) if d_max > 0.0 else 1.0
        else:
            self.bandwidth_ = float(self.bandwidth)
        w, self.bias_ = output_weights(np.exp(-d2 / self.bandwidth_**2), ya, self.ridge)
        self.weights_ = np.ascontiguousarray(w)
        return self

    def _cv_score(self, phi: NDArray[np.float64], y: NDArray[np.float64]) -> float:
        """Sum over outputs of k-fold held-out MSE / output variance, for the hidden outputs ``phi``."""
        rows = np.arange(y.shape[0])
        sse = np.zeros(y.shape[1])
        for block in fold_blocks(y.shape[0], self.folds):
            kept = np.concatenate([rows[: block.start], rows[block.stop :]])
            w, bias = output_weights(phi[kept], y[kept], self.ridge)
            sse += np.sum((y[block] - phi[block] @ w - bias) ** 2, axis=0)
        var = y.var(axis=0)
        return float(np.sum(sse / y.shape[0] / np.where(var > 0.0, var, 1.0)))

    def expansion(self) -> Expansion:
        """The trained network as a kernel expansion (its centres, output weights and bias)."""
        return Expansion(self.scaler_.mean, self.scaler_.scale, self.centres_, self.weights_,
                         1.0 / self.bandwidth_**2, self.bias_)

    def predict(self, x: ArrayLike) -> NDArray[np.float64]:
        """Network output at rows ``x`` (M, d) or one row (d,); shape (M, m), (M,), (m,) or () after y's."""
        q, single = as_queries(x, self.scaler_.mean.size)
        zq = np.ascontiguousarray(self.scaler_.apply(q))
        out = _k.kernel_sum(zq, self.centres_, self.weights_, 1.0 / self.bandwidth_**2) + self.bias_
        return shaped(out, single, self._one_output)
