"""The live 1 Hz mean of the hybrid's IMU inputs (``fusion.narx.SecondMean``) sums its samples strictly in
their order, whether they come one by one or in epochs of rows, and keeps what it was given."""

from __future__ import annotations

import numpy as np

from fusion.narx import SecondMean


def _in_order(rows: np.ndarray) -> np.ndarray:
    total = [0.0] * rows.shape[1]
    for row in rows.tolist():
        total = [a + b for a, b in zip(total, row, strict=True)]
    return np.array(total) / rows.shape[0]


def test_blocks_and_single_samples_give_the_in_order_mean_to_the_bit() -> None:
    rng = np.random.default_rng(3)
    samples = rng.standard_normal((100, 6)) * np.array([1e3, 1.0, 1e-3, 5.0, 1e-6, 20.0])
    blocks = SecondMean()
    ones = SecondMean()
    for k in range(0, 100, 5):  # 20 epochs of 5 samples, as the navigator hands them over
        blocks.add_rows(samples[k : k + 5])
        for s in samples[k : k + 5]:
            ones.add(s)
    want = _in_order(samples)  # a pairwise sum would differ in the last bits on these magnitudes
    np.testing.assert_array_equal(blocks.take(), want)
    np.testing.assert_array_equal(ones.take(), want)


def test_samples_changed_by_the_caller_after_adding_do_not_change_the_mean() -> None:
    acc = SecondMean()
    rows = np.ones((5, 6))
    one = np.full(6, 2.0)
    acc.add_rows(rows)
    acc.add(one)
    rows[:] = 100.0
    one[:] = 100.0
    np.testing.assert_array_equal(acc.take(), np.full(6, 7.0 / 6.0))


def test_a_mount_turns_each_sample_as_turning_it_alone_would() -> None:
    rng = np.random.default_rng(5)
    mount = rng.standard_normal((3, 3))
    acc = SecondMean(mount=mount)
    body = []
    for _ in range(20):  # epochs in sensor axes, each turned alone as the hybrid did before
        epoch = rng.standard_normal((5, 6)) * 10.0 ** rng.integers(-4, 4, (5, 6))
        acc.add_rows(epoch)
        body.append((epoch.reshape(-1, 2, 3) @ mount.T).reshape(-1, 6))
    assert acc.take().tobytes() == _in_order(np.concatenate(body)).tobytes()
