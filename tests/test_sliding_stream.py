"""fusion.sliding's streaming buffer over long inputs: one sample at a time and blocks larger than the
buffer, mixed, give the batch windows' numbers exactly; ``due`` says when the next window completes."""

from __future__ import annotations

import numpy as np
import pytest

from fusion.sliding import SlidingDenoiser, denoise_windows

RNG = np.random.default_rng(18)
N = 1900  # several times the buffer (two windows): rows are dropped and the buffer regrows on the way
T = np.arange(N) / 100.0
SIGNAL = np.column_stack([np.sin(T * (k + 1)) for k in range(6)]) + 0.05 * RNG.standard_normal((N, 6))


def _stream(sizes: list[int], method: str = "eitf") -> tuple[SlidingDenoiser, np.ndarray]:
    """Feed SIGNAL in blocks of ``sizes`` (cycled) and flush; a block comes out only when it reaches the
    ``due`` sample."""
    s = SlidingDenoiser(channels=6, method=method)
    out, fed, k = [], 0, 0
    while fed < N:
        size = min(sizes[k % len(sizes)], N - fed)
        k += 1
        due = s.due
        got = s.push(SIGNAL[fed : fed + size])
        assert (len(got) > 0) == (size >= due)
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


def test_samples_that_are_not_one_value_per_channel_are_refused():
    s = SlidingDenoiser(channels=6)
    with pytest.raises(ValueError, match="6 channels"):
        s.push(np.zeros((1, 3)))
    assert s.received == 0
