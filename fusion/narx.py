"""NARX inputs g(t) of eq. (21) from tapped delay lines: batch (a window's rows) and live (1 Hz, recursive).

The model of eq. (20) is delta P_E(t) = f[g(t)] + e(t), one output per axis (east, north, up, metres), with

    g(t) = [delta P_E(t-1), ..., delta P_E(t-q), u(t), u(t-1), ..., u(t-p)]           (eq. 21)

Feature layout (``NarxLayout``; width = 3 q + 7 (p + 1), 57 at p = q = 5), column by column:

- inner inputs, columns 0 .. 3q-1: column 3 (k-1) + a holds delta P_E_a(t-k), k = 1..q, a = 0 east,
  1 north, 2 up (m): lag 1 east, north, up, then lag 2, and so on. Every axis's model sees all three axes'
  lags (eq. 21's delta P_E is the vector), so the three models share one g(t) and, where their
  parameters agree, one kernel factorisation;
- exogenous inputs, columns 3q .. width-1: column 3q + 7 k + c holds u_c(t-k), k = 0..p, with
  c = 0, 1, 2 the accelerations x, y, z (m/s^2) and c = 3, 4, 5 the angular rates x, y, z (rad/s), body
  axes (x forward, y left, z up), each the mean over the second ending at that row (``second_means``,
  ``SecondMean``: the mean of the 20 Hz or 100 Hz samples of that second, so every sample counts, as the
  100 -> 20 Hz reduction by increments does; the 1 Hz mean of the 20 Hz stream equals that of the 100 Hz
  stream when the blocks align), and c = 6 the time since the window or outage began (s), for lag k
  tau(t) - k dt: negative for rows before the start.

Rows are ``dt`` = 1 s apart. A window's (or outage's) delta P_E is zero at its start, so the inner inputs
before the start are zero. The accelerations and rates before the start are real data where the caller has
them (``imu_before`` in batch; the live TDL keeps them across ``start``); lags older than any row seen hold
the oldest row, as a delay line does that was filled with its first input.

``training_rows`` builds g(t) for each row of a window; stack the windows' rows to train on several.
``NarxTDL`` builds the same rows live, one per second: in update mode the caller feeds the true
delta P_E after each step; in prediction mode ``predict`` feeds the model's own output back (closed loop).
Fed the same values, both give the same rows to the last bit.

The regressor f is any ``Regressor`` (``fit`` / ``predict``): ``regressor("lssvm")`` (the paper's
LSSVM-NARX) or ``regressor("rbf")`` (the RBF-network baseline of RBF/KF).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Protocol, Self, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusion.lssvm import LSSVM
from fusion.rbf import RBFNetwork

P = 5  # input-memory order (the paper's choice)
Q = 5  # output-memory order
N_OUT = 3  # delta P_E east, north, up
N_IMU = 6  # accel x y z, gyro x y z
N_U = N_IMU + 1  # and the time since the start
AXES = ("e", "n", "u")
U_NAMES = ("ax", "ay", "az", "gx", "gy", "gz", "tau")


@dataclass(frozen=True)
class NarxLayout:
    """Memory orders p (exogenous), q (inner) and row spacing dt (s) of the NARX inputs."""

    p: int = P
    q: int = Q
    dt: float = 1.0

    def __post_init__(self) -> None:
        if self.p < 0 or self.q < 0 or not self.dt > 0.0:
            raise ValueError(f"need p >= 0, q >= 0, dt > 0; got p={self.p}, q={self.q}, dt={self.dt}")

    @property
    def width(self) -> int:
        """Number of columns of g(t)."""
        return N_OUT * self.q + N_U * (self.p + 1)

    def inner(self, lag: int, axis: int) -> int:
        """Column of delta P_E_axis(t - lag), lag 1..q, axis 0 east / 1 north / 2 up."""
        if not (1 <= lag <= self.q and 0 <= axis < N_OUT):
            raise IndexError(f"no inner input for lag {lag}, axis {axis}")
        return N_OUT * (lag - 1) + axis

    def exogenous(self, lag: int, channel: int) -> int:
        """Column of u_channel(t - lag), lag 0..p, channel 0-2 accel, 3-5 gyro, 6 time since start."""
        if not (0 <= lag <= self.p and 0 <= channel < N_U):
            raise IndexError(f"no exogenous input for lag {lag}, channel {channel}")
        return N_OUT * self.q + N_U * lag + channel

    def names(self) -> list[str]:
        """Column names in order, e.g. ``dPE_e(t-1)``, ``ax(t)``, ``tau(t-5)``."""
        inner = [f"dPE_{a}(t-{k})" for k in range(1, self.q + 1) for a in AXES]
        exo = [f"{c}(t)" if k == 0 else f"{c}(t-{k})" for k in range(self.p + 1) for c in U_NAMES]
        return inner + exo


def _rows(a: ArrayLike, cols: int, name: str) -> NDArray[np.float64]:
    out = np.asarray(a, dtype=np.float64)
    if out.ndim == 1 and out.size == cols:
        out = out[None, :]
    if out.ndim != 2 or out.shape[1] != cols:
        raise ValueError(f"{name}: expected rows of {cols} values, got shape {np.shape(a)}")
    return out


def training_rows(
    layout: NarxLayout,
    dpe: ArrayLike,
    imu: ArrayLike,
    tau: ArrayLike | None = None,
    imu_before: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """g(t) for every row of one window: shape (n, layout.width); the targets are ``dpe`` itself.

    dpe: (n, 3) delta P_E east, north, up (m) at the window's rows, one per ``dt``.
    imu: (n, 6) 1 Hz means of accel (m/s^2) and gyro (rad/s), body axes, at the same rows.
    tau: (n,) time since the window began (s); default 0, dt, 2 dt, ...
    imu_before: (m, 6) rows just before the window, oldest first (up to p are used); default none.
    """
    y = _rows(dpe, N_OUT, "dpe")
    u = _rows(imu, N_IMU, "imu")
    n = y.shape[0]
    if u.shape[0] != n:
        raise ValueError(f"dpe has {n} rows, imu {u.shape[0]}")
    t = layout.dt * np.arange(n) if tau is None else np.asarray(tau, dtype=np.float64).reshape(n)
    before = np.empty((0, N_IMU)) if imu_before is None else _rows(imu_before, N_IMU, "imu_before")
    before = before[max(before.shape[0] - layout.p, 0) :]
    # pad both lines in front so that row i's lag k is at index i + pad - k
    y_line = np.vstack([np.zeros((layout.q, N_OUT)), y])
    u_line = np.vstack([before, u])
    hold = layout.p - before.shape[0]
    u_line = np.vstack([np.repeat(u_line[:1], hold, axis=0), u_line])
    g = np.empty((n, layout.width))
    for k in range(1, layout.q + 1):
        g[:, layout.inner(k, 0) : layout.inner(k, 0) + N_OUT] = y_line[layout.q - k : layout.q - k + n]
    for k in range(layout.p + 1):
        col = layout.exogenous(k, 0)
        g[:, col : col + N_IMU] = u_line[layout.p - k : layout.p - k + n]
        g[:, col + N_IMU] = t - k * layout.dt
    return g


@runtime_checkable
class Regressor(Protocol):
    """What the NARX needs of a learner: ``fit(x (N, d), y (N,) | (N, m))`` and ``predict(x)``."""

    def fit(self, x: ArrayLike, y: ArrayLike) -> Self: ...

    def predict(self, x: ArrayLike) -> NDArray[np.float64]: ...


class Predictor(Protocol):
    """What prediction mode needs of a trained model: ``predict(g)`` of one TDL input row (a trained
    ``Regressor``, or one wrapped to bound its outputs)."""

    def predict(self, g: NDArray[np.float64], /) -> NDArray[np.float64]: ...


REGRESSORS: dict[str, type] = {"lssvm": LSSVM, "rbf": RBFNetwork}


def regressor(name: str, **options: Any) -> Regressor:
    """A new, untrained regressor by name (``REGRESSORS``), constructed with ``options``."""
    try:
        cls = REGRESSORS[name]
    except KeyError:
        raise ValueError(f"unknown regressor {name!r}; choose one of {sorted(REGRESSORS)}") from None
    return cls(**options)


class NarxTDL:
    """Live tapped delay lines: one g(t) per second, fed true (update mode) or predicted (prediction mode)
    delta P_E.

    Per second: ``step(imu, tau)`` pushes u(t) and returns g(t); then either ``feed(dpe)`` with the true
    delta P_E(t) (update mode), or ``predict(imu, tau, model)`` does step, model.predict and feeds the
    prediction back (prediction mode), returning it. ``start()`` at the start of a window or outage zeroes
    the inner line; the accelerations and rates stay, as they are real data from before the start.
    """

    def __init__(self, layout: NarxLayout | None = None) -> None:
        self.layout = layout or NarxLayout()
        self._imu: deque[NDArray[np.float64]] = deque(maxlen=self.layout.p + 1)
        self._dpe: deque[NDArray[np.float64]] = deque(maxlen=max(self.layout.q, 1))
        self._waiting = False
        self._lags = np.arange(self.layout.p + 1) * self.layout.dt  # k dt of lag k (s)
        self.start()

    def start(self) -> None:
        """A window or outage begins: delta P_E before it is zero."""
        self._dpe.clear()
        for _ in range(self.layout.q):
            self._dpe.append(np.zeros(N_OUT))
        self._waiting = False

    def step(self, imu: ArrayLike, tau: float) -> NDArray[np.float64]:
        """Push u(t) = (1 Hz mean accel m/s^2, gyro rad/s, tau s since the start) and return g(t)."""
        if self._waiting:
            raise RuntimeError("feed() the delta P_E of the previous step before the next step()")
        row = np.asarray(imu, dtype=np.float64).reshape(N_IMU).copy()
        self._imu.append(row)
        lay = self.layout
        g = np.empty(lay.width)
        inner = N_OUT * lay.q
        if inner:
            lines = list(self._dpe)
            lines.reverse()  # lag 1 first: ``NarxLayout.inner``
            g[:inner] = np.concatenate(lines)
        exo = g[inner:].reshape(lay.p + 1, N_U)  # row k: u(t - k), ``NarxLayout.exogenous``
        held = list(self._imu)
        held.reverse()  # newest first; lags older than any row seen hold the oldest
        exo[: len(held), :N_IMU] = held
        exo[len(held) :, :N_IMU] = held[-1]
        exo[:, N_IMU] = tau - self._lags
        self._waiting = True
        return g

    def feed(self, dpe: ArrayLike) -> None:
        """delta P_E(t) (m, east north up) of the last step: true in update mode, predicted in prediction."""
        if not self._waiting:
            raise RuntimeError("feed() follows a step()")
        if self.layout.q:
            self._dpe.append(np.asarray(dpe, dtype=np.float64).reshape(N_OUT).copy())
        self._waiting = False

    def predict(self, imu: ArrayLike, tau: float, model: Predictor) -> NDArray[np.float64]:
        """Prediction mode, one second: g(t) from the lines, delta P_E(t) = model(g(t)), fed back; (3,) m."""
        y = np.asarray(model.predict(self.step(imu, tau)), dtype=np.float64).reshape(N_OUT)
        self.feed(y)
        return y


def second_means(samples: ArrayLike, rate: int) -> NDArray[np.float64]:
    """Means of consecutive blocks of ``rate`` samples (one second at ``rate`` Hz); a last partial block is
    dropped. (n, c) -> (n // rate, c)."""
    x = np.asarray(samples, dtype=np.float64)
    if rate < 1 or x.ndim != 2:
        raise ValueError(f"need rate >= 1 and (samples, channels); got rate {rate}, shape {x.shape}")
    n = x.shape[0] // rate
    return x[: n * rate].reshape(n, rate, x.shape[1]).mean(axis=1)


class SecondMean:
    """Live twin of ``second_means``: ``add`` each IMU sample, ``take`` the mean since the last take.

    Samples are copied into one buffer as they come and summed at ``take``, strictly in their order from
    zero as adding them one by one would (``accumulate`` adds left to right; a ``sum`` would pair them up):
    the same bits, one numpy call a second instead of one per epoch.

    ``mount`` (C_s^b, 3 x 3): the samples come in sensor axes (accel, gyro) and are turned into body axes
    at ``take``, all of the second's in one product, each sample's values those of turning it alone."""

    def __init__(self, channels: int = N_IMU, mount: ArrayLike | None = None) -> None:
        self._zero = np.zeros((1, channels))
        self._buf = np.empty((128, channels))  # the samples since the last take: rows 0 .. count - 1
        self._count = 0
        self._mount_t = None if mount is None else np.asarray(mount, dtype=np.float64).T
        if self._mount_t is not None and (self._mount_t.shape != (3, 3) or channels != N_IMU):
            raise ValueError(f"a mount turns six channels by a 3 x 3 matrix; got {channels} channels, "
                             f"mount {self._mount_t.T.shape}")

    def add(self, sample: ArrayLike) -> None:
        """One sample (accel m/s^2, gyro rad/s, concatenated)."""
        self.add_rows(np.asarray(sample, dtype=np.float64).reshape(1, -1))

    def add_rows(self, samples: NDArray[np.float64]) -> None:
        """Several samples (rows) at once (copied: the caller may change them afterwards)."""
        n, k = self._count, len(samples)
        if n + k > len(self._buf):
            grown = np.empty((2 * (n + k), self._buf.shape[1]))
            grown[:n] = self._buf[:n]
            self._buf = grown
        self._buf[n : n + k] = samples
        self._count = n + k

    def take(self) -> NDArray[np.float64]:
        """Mean of the samples added since the last take; raises RuntimeError if there were none."""
        if self._count == 0:
            raise RuntimeError("no IMU samples in this second")
        rows = self._buf[: self._count]
        if self._mount_t is not None:
            # every triad (each sample's accel, gyro) a row of one product: each row's values those of
            # turning its sample alone (tests/test_second_mean.py), in one BLAS call, not one per sample
            rows = (rows.reshape(-1, 3) @ self._mount_t).reshape(-1, N_IMU)
        total = np.add.accumulate(np.concatenate((self._zero, rows)), axis=0)[-1]
        mean = total / self._count
        self._count = 0
        return mean
