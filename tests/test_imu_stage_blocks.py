"""The de-noising IMU stage's two doors: one sample at a time (``push``, the live logger's) and blocks of
rows (``push_rows``, a batch run's), mixed in any way, give the same samples at the same times, bit for
bit, as the batch windows over the whole input; a single sample comes out at the very push that completes
a window, however the samples before it came."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.imu_stage import DenoisingStage
from fusion.sliding import denoise_windows

RNG = np.random.default_rng(24)
N = 1300
T = np.arange(N) / 100.0 + 7.0
X = np.column_stack([np.sin(T * (k + 1)) for k in range(6)]) + 0.05 * RNG.standard_normal((N, 6))
ROWS = np.column_stack([T, X])


def _feed(stage: DenoisingStage, sizes: list[int]) -> np.ndarray:
    """ROWS through ``stage`` in blocks of ``sizes`` (cycled; 1: one ``push``), then flushed, as rows."""
    out, fed, k = [], 0, 0
    while fed < N:
        size = min(sizes[k % len(sizes)], N - fed)
        k += 1
        if size == 1:
            due = stage.due
            got = stage.push(T[fed], tuple(X[fed, :3]), tuple(X[fed, 3:]))
            assert (len(got) > 0) == (due == 1)  # out at the push that completes a window, not later
            out.extend((t, *a, *g) for t, a, g in got)
        else:
            due = stage.due
            got_rows = stage.push_rows(ROWS[fed : fed + size])
            assert got_rows.shape[1] == 7
            assert (len(got_rows) > 0) == (size >= due)
            out.extend(map(tuple, got_rows.tolist()))
        fed += size
    out.extend((t, *a, *g) for t, a, g in stage.flush())
    return np.array(out)


@pytest.mark.parametrize("sizes", [[1], [300], [1, 1, 40, 1, 17, 1, 1, 600], [5, 1, 16, 1, 2]])
@pytest.mark.parametrize("raw", [(), (3, 4)])
def test_single_samples_and_blocks_give_the_batch_windows_at_their_times(sizes, raw):
    got = _feed(DenoisingStage("eitf", raw=raw), sizes)
    want = X.copy()
    cols = [c for c in range(6) if c not in raw]
    want[:, cols] = denoise_windows(X[:, cols], "eitf")
    np.testing.assert_array_equal(got[:, 0], T)  # every sample once, in order, at its own time
    np.testing.assert_array_equal(got[:, 1:], want)


def test_a_flush_before_the_first_window_gives_every_sample_back_de_noised():
    stage = DenoisingStage("eitf")
    for i in range(200):
        assert stage.push(T[i], tuple(X[i, :3]), tuple(X[i, 3:])) == []
    assert len(stage.push_rows(ROWS[200:230])) == 0
    out = stage.flush()
    assert [s[0] for s in out] == list(T[:230])
    np.testing.assert_array_equal(np.array([(*a, *g) for _, a, g in out]), denoise_windows(X[:230], "eitf"))
    assert stage.flush() == []
