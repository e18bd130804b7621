"""fusion.narx: the g(t) layout of eq. (21) on hand-built sequences, the live TDL against the batch rows in
update and prediction (closed-loop) mode, the 1 Hz means, and the regressor registry."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.lssvm import LSSVM
from fusion.narx import (
    NarxLayout,
    NarxTDL,
    Regressor,
    SecondMean,
    regressor,
    second_means,
    training_rows,
)
from fusion.rbf import RBFNetwork

DPE = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]])
IMU = np.array([[10.0 * (i + 1) + c for c in range(6)] for i in range(3)])  # row i: 10(i+1) .. 10(i+1)+5
BEFORE = -np.arange(1.0, 7.0)[None, :]  # one row before the window: -1 .. -6


def test_layout_on_a_hand_built_window() -> None:
    """p = 1, q = 2: [dPE(t-1) e n u, dPE(t-2) e n u, u(t) ax..gz tau, u(t-1) ax..gz tau]."""
    layout = NarxLayout(p=1, q=2)
    assert layout.width == 20
    assert layout.names() == [
        "dPE_e(t-1)", "dPE_n(t-1)", "dPE_u(t-1)", "dPE_e(t-2)", "dPE_n(t-2)", "dPE_u(t-2)",
        "ax(t)", "ay(t)", "az(t)", "gx(t)", "gy(t)", "gz(t)", "tau(t)",
        "ax(t-1)", "ay(t-1)", "az(t-1)", "gx(t-1)", "gy(t-1)", "gz(t-1)", "tau(t-1)",
    ]  # fmt: skip
    g = training_rows(layout, DPE, IMU, tau=[0.0, 1.0, 2.0], imu_before=BEFORE)
    expected = np.array([
        [0, 0, 0, 0, 0, 0, 10, 11, 12, 13, 14, 15, 0, -1, -2, -3, -4, -5, -6, -1],
        [1, 2, 3, 0, 0, 0, 20, 21, 22, 23, 24, 25, 1, 10, 11, 12, 13, 14, 15, 0],
        [4, 5, 6, 1, 2, 3, 30, 31, 32, 33, 34, 35, 2, 20, 21, 22, 23, 24, 25, 1],
    ], dtype=float)  # fmt: skip
    np.testing.assert_array_equal(g, expected)


def test_without_earlier_rows_the_oldest_row_is_held() -> None:
    layout = NarxLayout(p=2, q=1)
    g = training_rows(layout, DPE[:2], IMU[:2], tau=[5.0, 6.0])
    expected = np.array([
        [0, 0, 0, 10, 11, 12, 13, 14, 15, 5, 10, 11, 12, 13, 14, 15, 4, 10, 11, 12, 13, 14, 15, 3],
        [1, 2, 3, 20, 21, 22, 23, 24, 25, 6, 10, 11, 12, 13, 14, 15, 5, 10, 11, 12, 13, 14, 15, 4],
    ], dtype=float)  # fmt: skip
    np.testing.assert_array_equal(g, expected)


def test_default_layout_is_the_papers() -> None:
    layout = NarxLayout()
    assert (layout.p, layout.q, layout.dt, layout.width) == (5, 5, 1.0, 57)
    names = layout.names()
    assert names[layout.inner(1, 0)] == "dPE_e(t-1)" and layout.inner(1, 0) == 0
    assert names[layout.inner(5, 2)] == "dPE_u(t-5)" and layout.inner(5, 2) == 14
    assert names[layout.exogenous(0, 0)] == "ax(t)" and layout.exogenous(0, 0) == 15
    assert names[layout.exogenous(2, 5)] == "gz(t-2)" and layout.exogenous(2, 5) == 34
    assert names[layout.exogenous(5, 6)] == "tau(t-5)" and layout.exogenous(5, 6) == 56
    with pytest.raises(IndexError):
        layout.inner(0, 0)
    with pytest.raises(IndexError):
        layout.exogenous(6, 0)


@settings(max_examples=40, deadline=None)
@given(p=st.integers(0, 6), q=st.integers(0, 6), n=st.integers(0, 30))
def test_rows_have_the_layout_width_and_distinct_names(p: int, q: int, n: int) -> None:
    layout = NarxLayout(p=p, q=q)
    rng = np.random.default_rng(n)
    g = training_rows(layout, rng.standard_normal((n, 3)), rng.standard_normal((n, 6)))
    assert g.shape == (n, layout.width) == (n, 3 * q + 7 * (p + 1))
    assert len(set(layout.names())) == layout.width


def window(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.standard_normal((n, 3)), rng.standard_normal((n, 6))


@pytest.mark.parametrize(("p", "q"), [(5, 5), (2, 4), (0, 3), (3, 0)])
def test_live_update_mode_equals_the_batch_rows(p: int, q: int) -> None:
    """A previous window, then start(): the live rows equal training_rows with the previous IMU rows."""
    layout = NarxLayout(p=p, q=q)
    rng = np.random.default_rng(p * 10 + q)
    dpe0, imu0 = window(rng, 7)
    dpe1, imu1 = window(rng, 12)
    tdl = NarxTDL(layout)
    for i in range(7):
        tdl.step(imu0[i], float(i))
        tdl.feed(dpe0[i])
    tdl.start()
    live = []
    for i in range(12):
        live.append(tdl.step(imu1[i], float(i)))
        tdl.feed(dpe1[i])
    np.testing.assert_array_equal(np.array(live), training_rows(layout, dpe1, imu1, imu_before=imu0))
    fresh = NarxTDL(layout)
    first = []
    for i in range(7):
        first.append(fresh.step(imu0[i], float(i)))
        fresh.feed(dpe0[i])
    np.testing.assert_array_equal(np.array(first), training_rows(layout, dpe0, imu0))


@settings(max_examples=40, deadline=None)
@given(p=st.integers(0, 6), q=st.integers(0, 6), before=st.integers(0, 9), n=st.integers(1, 20),
       seed=st.integers(0, 2**32 - 1))
def test_live_rows_equal_batch_rows_for_any_orders(p: int, q: int, before: int, n: int, seed: int) -> None:
    layout = NarxLayout(p=p, q=q)
    rng = np.random.default_rng(seed)
    imu_before, (dpe, imu) = rng.standard_normal((before, 6)), window(rng, n)
    tau = rng.uniform(0.0, 50.0) + np.arange(n)
    tdl = NarxTDL(layout)
    for row in imu_before:
        tdl.step(row, 0.0)
        tdl.feed(rng.standard_normal(3))  # the previous window's delta P_E: forgotten at start()
    tdl.start()
    live = []
    for i in range(n):
        live.append(tdl.step(imu[i], float(tau[i])))
        tdl.feed(dpe[i])
    batch = training_rows(layout, dpe, imu, tau, imu_before if before else None)
    np.testing.assert_array_equal(np.array(live), batch)


class KnownNarx:
    """A real NARX system as a regressor: damped inner dynamics driven by accel, yaw rate and time."""

    def __init__(self, layout: NarxLayout) -> None:
        self.layout = layout

    def fit(self, x: np.ndarray, y: np.ndarray) -> KnownNarx:
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        g = np.atleast_2d(x)
        lay = self.layout
        lag1 = g[:, lay.inner(1, 0) : lay.inner(1, 0) + 3]
        lag2 = g[:, lay.inner(2, 0) : lay.inner(2, 0) + 3]
        ax, gz, tau = g[:, lay.exogenous(0, 0)], g[:, lay.exogenous(1, 5)], g[:, lay.exogenous(0, 6)]
        drive = np.column_stack([np.tanh(ax), np.sin(gz), 0.1 * ax * gz]) * (1.0 + 0.02 * tau)[:, None]
        y = 1.5 * lag1 - 0.6 * lag2 + 0.1 * drive
        return y[0] if np.ndim(x) == 1 else y


def test_prediction_mode_feeds_its_outputs_back_as_the_batch_layout_says() -> None:
    """Closed loop with a known system: the batch rows built from its own outputs reproduce every output,
    which holds only if each fed-back value sits in the lag columns the layout names."""
    layout = NarxLayout()
    model = KnownNarx(layout)
    assert isinstance(model, Regressor)
    rng = np.random.default_rng(7)
    before, imu = rng.standard_normal((9, 6)), rng.standard_normal((45, 6))
    tdl = NarxTDL(layout)
    for row in before:
        tdl.step(row, -1.0)
        tdl.feed(np.zeros(3))
    tdl.start()
    outputs = np.array([tdl.predict(imu[i], float(i), model) for i in range(45)])
    assert np.abs(outputs).max() > 0.1  # the system moved
    rows = training_rows(layout, outputs, imu, imu_before=before)
    np.testing.assert_array_equal(model.predict(rows), outputs)


def vehicle_inputs(rng: np.random.Generator, n: int = 45) -> np.ndarray:
    """Stationary, smooth 1 Hz accel and rate stand-ins: AR(1), coefficient 0.9, unit variance."""
    u = np.empty((n, 6))
    x = rng.standard_normal(6)
    for i in range(n):
        x = 0.9 * x + np.sqrt(1.0 - 0.81) * rng.standard_normal(6)
        u[i] = x
    return u


def test_lssvm_narx_trained_on_windows_bridges_an_outage() -> None:
    """Trained on six 45 s windows of the known system, the LSSVM-NARX predicts a new window: one step
    ahead from the true lags closely, and closed loop over all 45 s clearly better than assuming no error
    (the KF-only bridge)."""
    layout = NarxLayout()
    truth = KnownNarx(layout)
    rng = np.random.default_rng(11)

    def run(imu: np.ndarray, model: Regressor) -> np.ndarray:
        tdl = NarxTDL(layout)
        return np.array([tdl.predict(imu[i], float(i), model) for i in range(imu.shape[0])])

    xs, ys = [], []
    for _ in range(6):
        imu = vehicle_inputs(rng)
        dpe = run(imu, truth)
        xs.append(training_rows(layout, dpe, imu))
        ys.append(dpe)
    coarse = {"r_grid": np.logspace(0.0, 6.0, 4), "bandwidth_grid": np.sqrt(57.0) * np.logspace(-0.5, 1.5, 5)}
    model = LSSVM(**coarse).fit(np.vstack(xs), np.vstack(ys))  # a coarse grid keeps the test short
    imu = vehicle_inputs(rng)
    expected = run(imu, truth)
    rms_zero = np.sqrt(np.mean(expected**2))
    one_step = model.predict(training_rows(layout, expected, imu))
    assert np.sqrt(np.mean((one_step - expected) ** 2)) < 0.15 * rms_zero
    closed = run(imu, model)
    assert np.sqrt(np.mean((closed - expected) ** 2)) < 0.6 * rms_zero


def test_step_and_feed_alternate() -> None:
    tdl = NarxTDL()
    with pytest.raises(RuntimeError):
        tdl.feed(np.zeros(3))
    tdl.step(np.zeros(6), 0.0)
    with pytest.raises(RuntimeError):
        tdl.step(np.zeros(6), 1.0)


def test_start_zeroes_the_inner_line_and_keeps_the_imu() -> None:
    layout = NarxLayout(p=1, q=1)
    tdl = NarxTDL(layout)
    tdl.step(np.full(6, 2.0), 0.0)
    tdl.feed([1.0, 1.0, 1.0])
    tdl.start()
    g = tdl.step(np.full(6, 3.0), 0.0)
    np.testing.assert_array_equal(g, [0, 0, 0, 3, 3, 3, 3, 3, 3, 0, 2, 2, 2, 2, 2, 2, -1])


def test_second_means_live_and_batch_agree() -> None:
    rng = np.random.default_rng(3)
    samples = rng.standard_normal((100 * 4 + 37, 6))  # four whole seconds at 100 Hz and a partial one
    batch = second_means(samples, 100)
    assert batch.shape == (4, 6)
    acc = SecondMean()
    live = []
    for i, s in enumerate(samples[:400]):
        acc.add(s)
        if i % 100 == 99:
            live.append(acc.take())
    np.testing.assert_allclose(np.array(live), batch, rtol=1e-12, atol=1e-14)
    twenty_hz = second_means(samples[:400], 5)  # 100 -> 20 Hz means of increments, then 1 Hz
    np.testing.assert_allclose(second_means(twenty_hz, 20), batch, rtol=1e-12, atol=1e-14)
    with pytest.raises(RuntimeError):
        acc.take()


def test_regressors_by_name() -> None:
    assert isinstance(regressor("lssvm", r=2.0), LSSVM)
    assert isinstance(regressor("rbf", centres=8), RBFNetwork)
    for name in ("lssvm", "rbf"):
        assert isinstance(regressor(name), Regressor)
    with pytest.raises(ValueError):
        regressor("mlp")


def test_bad_windows_are_refused() -> None:
    with pytest.raises(ValueError):
        training_rows(NarxLayout(), np.zeros((4, 3)), np.zeros((5, 6)))
    with pytest.raises(ValueError):
        training_rows(NarxLayout(), np.zeros((4, 2)), np.zeros((4, 6)))
    with pytest.raises(ValueError):
        NarxLayout(p=-1)
