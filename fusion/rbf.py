"""Gaussian RBF network: the learning baseline of the paper's RBF/KF method (section 6.3), same interface
as ``fusion.lssvm.LSSVM``.

f(x) = sum_j w_j exp(-||z - c_j||^2 / s^2) + w_0, with z the standardised features (``Standardizer``: training
mean and scale, as for the LSSVM) and the same bandwidth convention as the LSSVM's kernel.

- Centres c_j: k-means of the standardised training rows (``scipy.cluster.vq.kmeans2``, k-means++ start,
  fixed seed, so a fit is repeatable), or every training row (``centres="points"``, or k >= N).
- Bandwidth s: given, or Haykin's rule for Gaussian RBF networks, sigma = d_max / sqrt(2 k) in
  exp(-d^2 / (2 sigma^2)), i.e. s = d_max / sqrt(k) here, with d_max the largest distance between centres.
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
from fusion.lssvm import Standardizer, as_features, as_queries, as_targets, shaped

CENTRES = 20
RIDGE = 1e-6


class RBFNetwork:
    """Gaussian RBF network regressor.

    centres: number k of k-means centres, or "points" for one centre per training row.
    bandwidth: s in standardised feature units, or None for Haykin's rule (module docstring).
    ridge: penalty on the output weights, per training row (>= 0).
    seed: seed of the k-means start.

    After ``fit``: ``centres_`` (k, d) standardised, ``bandwidth_``, ``weights_`` (k, m), ``bias_`` (m,).
    """

    def __init__(
        self,
        centres: int | Literal["points"] = CENTRES,
        bandwidth: float | None = None,
        *,
        ridge: float = RIDGE,
        seed: int = 0,
    ) -> None:
        if centres != "points" and not (isinstance(centres, int) and centres >= 1):
            raise ValueError(f"centres must be a count >= 1 or 'points', got {centres!r}")
        if bandwidth is not None and not bandwidth > 0.0:
            raise ValueError(f"bandwidth must be > 0, got {bandwidth}")
        if not ridge >= 0.0:
            raise ValueError(f"ridge must be >= 0, got {ridge}")
        self.centres = centres
        self.bandwidth = bandwidth
        self.ridge = ridge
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
        if self.bandwidth is not None:
            self.bandwidth_ = float(self.bandwidth)
        else:
            d_max = float(pdist(c).max()) if c.shape[0] > 1 else 0.0
            self.bandwidth_ = d_max / np.sqrt(c.shape[0]) if d_max > 0.0 else 1.0
        phi = np.exp(-cdist(z, c, "sqeuclidean") / self.bandwidth_**2)
        phi_mean, y_mean = phi.mean(axis=0), ya.mean(axis=0)
        pc, yc = phi - phi_mean, ya - y_mean
        gram = pc.T @ pc + xa.shape[0] * self.ridge * np.eye(c.shape[0])
        # lstsq when the ridge is zero: centred columns of Phi can be exactly dependent
        w = solve(gram, pc.T @ yc, assume_a="pos") if self.ridge > 0.0 else np.linalg.lstsq(pc, yc)[0]
        self.weights_ = np.ascontiguousarray(w)
        self.bias_ = y_mean - phi_mean @ w
        return self

    def predict(self, x: ArrayLike) -> NDArray[np.float64]:
        """Network output at rows ``x`` (M, d) or one row (d,); shape (M, m), (M,), (m,) or () after y's."""
        q, single = as_queries(x, self.scaler_.mean.size)
        zq = np.ascontiguousarray(self.scaler_.apply(q))
        out = _k.kernel_sum(zq, self.centres_, self.weights_, 1.0 / self.bandwidth_**2) + self.bias_
        return shaped(out, single, self._one_output)
