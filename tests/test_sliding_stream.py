"""fusion.sliding's streaming buffer over long inputs: one sample at a time (the live stage's path) and
blocks larger than the buffer, mixed, give the batch windows' numbers exactly."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.sliding import SlidingDenoiser, denoise_windows

RNG = np.random.default_rng(18)
N = 1900  # several times the buffer (two windows): rows are dropped and the buffer regrows on the way
T = np.arange(N) / 100.0
SIGNAL = np.column_stack([np.sin(T * (k + 1)) for k in range(6)]) + 0.05 * RNG.standard_normal((N, 6))


def _stream(sizes: list[int], method: str = "eitf") -> tuple[SlidingDenoiser, np.ndarray]:
    """Feed SIGNAL in blocks of ``sizes`` (cycled; 1 means one ``push_one``) and flush."""
    s = SlidingDenoiser(channels=6, method=method)
    out, fed, k = [], 0, 0
    while fed < N:
        size = min(sizes[k % len(sizes)], N - fed)
        k += 1
        if size == 1:
            got = s.push_one(tuple(SIGNAL[fed]))
        else:
            got = s.push(SIGNAL[fed : fed + size])
        fed += size
        out.append(np.array(got))
        if s.received >= s.window:
            assert s.received - s.latency <= s.emitted <= s.received - s.guard
    out.append(s.flush())
    return s, np.concatenate(out)


@pytest.mark.parametrize("sizes", [[1], [1, 1, 1, 700, 1, 5], [600], [1, 1100, 1]])
def test_long_streams_equal_the_batch_windows(sizes):
    s, got = _stream(sizes)
    assert s.emitted == s.received == N
    np.testing.assert_array_equal(got, denoise_windows(SIGNAL, "eitf"))


def test_one_sample_that_is_not_one_value_per_channel_is_refused():
    s = SlidingDenoiser(channels=6)
    with pytest.raises(ValueError, match="6 channels"):
        s.push_one((0.0, 1.0, 2.0))
    assert s.received == 0
