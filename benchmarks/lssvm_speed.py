"""LSSVM training and prediction time at the hybrid's sizes, against a plain dense solve of eq. (29).

    python benchmarks/lssvm_speed.py [--runs 3] [--predictions 300]

Rows are NARX inputs at p = q = 5 (57 columns) built by ``fusion.narx.training_rows`` from 45 s windows:
1 Hz means of the real rtklibexplorer drive's IMU where the file is there (else a synthetic stand-in) and a
synthetic, smoothly growing delta P_E (east, north, up); N = 45, 135, 225, 450 rows = 1, 3, 5, 10 windows.

- fixed: r and s given. Ours: ``LSSVM(r, s).fit`` (numba distances, one Cholesky, two right-hand sides).
  Baseline: scipy ``cdist`` kernel and ``scipy.linalg.solve`` of the whole (N+1) x (N+1) system, three
  outputs as three right-hand sides of one solve.
- CV: 5-fold over the default grid (11 bandwidths x 17 r). Ours: ``LSSVM().fit`` (one eigendecomposition
  per bandwidth, exact fast k-fold, then the final fit). Baseline: per grid point and fold, the dense solve
  of the training rows' system and the prediction of the held-out rows, then the final dense fit.
- prediction: one sample at a time (the 1 Hz live path). Ours: ``LSSVM.predict`` (numba kernel sum).
  Baseline: standardise, ``cdist``, exp, dot.
- live step: ``NarxTDL.predict`` per second of an outage (delay lines, prediction, feedback).

Times are best of ``--runs``; ratios are baseline / ours (above 1: ours is faster). Each row also checks
that both give the same answer. OpenBLAS threads follow ``OPENBLAS_NUM_THREADS`` (printed); on a machine
shared with other jobs, one thread is usually faster for these sizes.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from _cold_start import first_call  # benchmarks/ beside this script
from scipy.linalg import solve
from scipy.spatial.distance import cdist

from fusion.lssvm import LSSVM, fold_blocks
from fusion.narx import NarxLayout, NarxTDL, second_means, training_rows

# BSD-3 data, kept in the repository with its licence
DRIVE = Path(__file__).resolve().parents[1] / "tests" / "data" / "rtklibexplorer-drive0708" / "imu_1934.csv"
G = 9.80665
SIZES = (45, 135, 225, 450)
WINDOW = 45  # s
FIXED = (100.0, 20.0)  # r, s of the fixed-parameter rows


def imu_seconds() -> tuple[np.ndarray, str]:
    """1 Hz means of accel (m/s^2) and gyro (rad/s): the real drive at 100 Hz, or a synthetic stand-in."""
    if DRIVE.exists():
        raw = np.loadtxt(DRIVE, delimiter=",")[1:-1, :6]  # g and deg/s; first and last lines may be partial
        si = np.column_stack([raw[:, :3] * G, np.radians(raw[:, 3:])])
        return second_means(si, 100), "rtklibexplorer drive IMU"
    rng = np.random.default_rng(0)
    t = np.arange(600.0)
    slow = np.column_stack([np.sin(2 * np.pi * f * t) for f in (0.01, 0.013, 0.007, 0.02, 0.011, 0.017)])
    return slow + 0.1 * rng.standard_normal(slow.shape), "synthetic IMU"


def narx_rows(n: int, imu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """n NARX rows from consecutive 45 s windows, with a delta P_E that grows like a drifting INS error."""
    layout = NarxLayout()
    rng = np.random.default_rng(n)
    xs, ys = [], []
    for w in range(n // WINDOW):
        u = imu[w * WINDOW : (w + 1) * WINDOW]
        tau = np.arange(WINDOW, dtype=float)
        drift = rng.normal(0.0, 0.02, 3) * tau[:, None] ** 2 + 0.05 * np.cumsum(u[:, [0, 1, 5]], axis=0)
        xs.append(training_rows(layout, drift, u, tau, imu[max(w * WINDOW - layout.p, 0) : w * WINDOW]))
        ys.append(drift)
    return np.vstack(xs), np.vstack(ys)


def standardise(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mean, scale = x.mean(axis=0), x.std(axis=0)
    scale[scale == 0.0] = 1.0
    return (x - mean) / scale, mean, scale


def dense_fit(z: np.ndarray, y: np.ndarray, r: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Baseline: b (m,) and alpha (N, m) from one dense solve of eq. (29)."""
    n = z.shape[0]
    a = np.zeros((n + 1, n + 1))
    a[0, 1:] = a[1:, 0] = 1.0
    a[1:, 1:] = np.exp(-cdist(z, z, "sqeuclidean") / s**2) + np.eye(n) / r
    sol = solve(a, np.vstack([np.zeros((1, y.shape[1])), y]), check_finite=False)
    return sol[0], sol[1:]


def dense_cv(
    z: np.ndarray, y: np.ndarray, bandwidths: np.ndarray, rs: np.ndarray
) -> list[tuple[float, float]]:
    """Baseline: 5-fold CV by refitting per grid point and fold, then the final fits; (s, r) per output."""
    n = z.shape[0]
    rows = np.arange(n)
    sse = np.zeros((bandwidths.size, rs.size, y.shape[1]))
    for i, s in enumerate(bandwidths):
        for j, r in enumerate(rs):
            for block in fold_blocks(n, 5):
                held = rows[block]
                kept = np.setdiff1d(rows, held)
                b, alpha = dense_fit(z[kept], y[kept], r, s)
                pred = np.exp(-cdist(z[held], z[kept], "sqeuclidean") / s**2) @ alpha + b
                sse[i, j] += np.sum((y[held] - pred) ** 2, axis=0)
    picks = []
    for col in range(y.shape[1]):
        i, j = np.unravel_index(np.argmin(sse[:, :, col]), sse.shape[:2])
        dense_fit(z, y[:, [col]], rs[j], bandwidths[i])
        picks.append((float(bandwidths[i]), float(rs[j])))
    return picks


def best_of(fn: Callable[[], object], runs: int) -> float:
    best = np.inf
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def cold_start() -> tuple[float, float]:
    """Seconds for the first fit and prediction in a new process, after the imports: with an empty numba
    cache (compile), then with the cache it filled (load)."""
    code = (
        "import time, numpy as np; from fusion.lssvm import LSSVM; "
        "x = np.random.default_rng(0).standard_normal((45, 57)); t = time.perf_counter(); "
        "LSSVM(10.0, 8.0).fit(x, x[:, :3]).predict(x[0]); print(time.perf_counter() - t)"
    )
    return first_call(code)


def measure(n: int, imu: np.ndarray, runs: int, predictions: int) -> str:
    """One table row for N = n."""
    r, s = FIXED
    x, y = narx_rows(n, imu)
    z, mean, scale = standardise(x)
    ours = LSSVM(r, s)
    t_fit = best_of(lambda: ours.fit(x, y), runs)
    t_dense = best_of(lambda: dense_fit(z, y, r, s), runs)
    b, alpha = dense_fit(z, y, r, s)
    diff = max(np.abs(ours.alpha_ - alpha).max() / np.abs(alpha).max(),
               np.abs(ours.b_ - b).max() / np.abs(b).max())

    cv = LSSVM()
    t_cv = best_of(lambda: cv.fit(x, y), runs)
    t0 = time.perf_counter()
    picks = dense_cv(z, y, cv.bandwidth_grid_, cv.r_grid_)
    t_dense_cv = time.perf_counter() - t0  # one run: the baseline takes seconds
    same = picks == list(zip(cv.bandwidth_.tolist(), cv.r_.tolist(), strict=True))

    def dense_predict(q: np.ndarray) -> np.ndarray:
        return np.exp(-cdist((q[None, :] - mean) / scale, z, "sqeuclidean") / s**2)[0] @ alpha + b

    queries = x[np.arange(predictions) % n] + 0.01
    t_pred = best_of(lambda: [ours.predict(q) for q in queries], runs) / predictions
    t_dpred = best_of(lambda: [dense_predict(q) for q in queries], runs) / predictions
    pred_diff = max(np.abs(ours.predict(q) - dense_predict(q)).max() for q in queries[:20])
    pred_diff /= np.abs(y).max()
    return (f"{n:>4} | {t_fit * 1e3:8.2f} {t_dense * 1e3:8.2f} {t_dense / t_fit:5.1f}x | {t_cv * 1e3:8.1f} "
            f"{t_dense_cv * 1e3:11.0f} {t_dense_cv / t_cv:5.1f}x {'yes' if same else 'no':>9} | "
            f"{t_pred * 1e6:10.1f} {t_dpred * 1e6:8.1f} {t_dpred / t_pred:5.1f}x | "
            f"{max(diff, pred_diff):12.1e}")


def live_step(n: int, imu: np.ndarray, runs: int, steps: int) -> float:
    """Seconds per closed-loop step of the live TDL with an LSSVM trained on n rows."""
    model = LSSVM(*FIXED).fit(*narx_rows(n, imu))
    rows = imu[np.arange(steps) % imu.shape[0]]

    def outage() -> None:
        tdl = NarxTDL()
        for i, row in enumerate(rows):
            tdl.predict(row, float(i), model)

    return best_of(outage, runs) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--predictions", type=int, default=300)
    a = ap.parse_args()
    imu, source = imu_seconds()
    x0, y0 = narx_rows(45, imu)
    LSSVM(*FIXED).fit(x0, y0).predict(x0[0])  # compile (or load the cache) outside the timing
    print(f"LSSVM-NARX, p = q = 5 (57 features), 3 outputs, {source}; best of {a.runs}; "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print(f"{'N':>4} | {'fixed ms':>8} {'dense ms':>8} {'ratio':>6} | {'CV ms':>8} {'dense CV ms':>11} "
          f"{'ratio':>6} {'same pick':>9} | {'predict us':>10} {'dense us':>8} {'ratio':>6} | "
          f"{'max rel diff':>12}")
    for n in SIZES:
        print(measure(n, imu, a.runs, a.predictions), flush=True)
    print("\nlive 1 Hz prediction step, NarxTDL.predict (TDL rows + model + feedback), per second:")
    for n in SIZES:
        print(f"  N = {n:>3}: {live_step(n, imu, a.runs, a.predictions) * 1e6:6.1f} us")
    cold, warm = cold_start()
    print(f"\nfirst fit + prediction in a new process (after imports): {cold:.1f} s with an empty numba "
          f"cache, {warm:.2f} s with it filled")


if __name__ == "__main__":
    main()
