"""Sliding-window de-noising for the live path (the paper's step 6), per channel, and its batch twin.

Windows of ``window`` samples start every ``hop`` samples. Each window is de-noised whole, and only a
block of ``hop`` samples that ends ``guard`` samples before the window's newest sample is output: the
newest ``guard`` samples still sit at the window's edge, where EMD's envelopes are least certain, and
wait for the next windows. So:

- the first window outputs its first ``window - guard`` samples (nothing older exists to do better);
- every later window outputs the next ``hop`` samples;
- at the end of the data, one last window over the newest ``window`` samples outputs what is left;
- output latency: a sample leaves between ``guard`` and ``guard + hop - 1`` samples after it arrived
  (``latency`` is the worst case), after the first ``window`` samples have filled the window.

With the defaults at 100 Hz: 2.56 s windows, one every 0.16 s, worst-case latency 0.31 s.

``denoise_windows`` runs exactly the same windows over a whole recording; ``SlidingDenoiser`` fed the
same samples in blocks of any size returns the same numbers.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusion.denoise import channels_denoiser

WINDOW = 256
HOP = 16
GUARD = 16


def check_geometry(window: int, hop: int, guard: int) -> None:
    """Raise ValueError unless a window can hold its guard and one hop (all in samples)."""
    if hop < 1 or guard < 0 or window < guard + hop:
        raise ValueError(f"need hop >= 1, guard >= 0 and window >= guard + hop; got {window}, {hop}, {guard}")


def _as_channels(x: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        return a[:, None]
    if a.ndim != 2:
        raise ValueError(f"expected samples x channels, got shape {a.shape}")
    return a


def denoise_windows(
    x: ArrayLike,
    method: str = "eitf",
    window: int = WINDOW,
    hop: int = HOP,
    guard: int = GUARD,
    options: Mapping[str, float] | None = None,
) -> NDArray[np.float64]:
    """Batch form: ``x`` (samples, or samples x channels) de-noised window by window as live.

    ``options`` go to the de-noiser (``fusion.denoise.denoiser``).
    """
    check_geometry(window, hop, guard)
    fn = channels_denoiser(method, **(options or {}))
    a = _as_channels(x)
    n = a.shape[0]
    out = np.empty_like(a)
    if n <= window:
        out[:] = fn(a)
        return out.reshape(np.shape(x))
    final = window - guard  # a window's samples up to here are final
    out[:final] = fn(a[:window])[:final]
    done = final
    start = hop
    while start + window <= n:
        out[done : done + hop] = fn(a[start : start + window])[final - hop : final]
        done += hop
        start += hop
    out[done:] = fn(a[n - window :])[window - (n - done) :]
    return out.reshape(np.shape(x))


class SlidingDenoiser:
    """Streaming form: push samples as they arrive, get de-noised samples ``latency`` later at most.

    ``push`` takes an array of samples (1-D for one channel, or samples x ``channels``) and returns the
    samples that became final, in order, shaped (count, ``channels``); ``flush`` at the end of the data
    returns the rest; ``due`` says how many more samples complete the next window. Output sample k is
    input sample k de-noised; ``emitted`` counts them. ``options`` go to the de-noiser
    (``fusion.denoise.denoiser``).
    """

    def __init__(
        self,
        channels: int = 1,
        method: str = "eitf",
        window: int = WINDOW,
        hop: int = HOP,
        guard: int = GUARD,
        options: Mapping[str, float] | None = None,
    ) -> None:
        check_geometry(window, hop, guard)
        self.channels = channels
        self.method = method
        self.window = window
        self.hop = hop
        self.guard = guard
        self._fn = channels_denoiser(method, **(options or {}))
        # samples from input index self._base on in the first self._filled rows; the rows no window can
        # reach any more are dropped only when the buffer is full, so a sample costs one row write
        self._buf = np.empty((2 * window, channels))
        self._filled = 0
        self._base = 0
        self._next_start = 0  # input index where the next window starts
        self.received = 0
        self.emitted = 0
        self._none = np.empty((0, channels))
        self._none.flags.writeable = False  # returned whenever nothing became final

    @property
    def latency(self) -> int:
        """Worst-case samples between a sample's arrival and its output (after the first window)."""
        return self.guard + self.hop - 1

    def push(self, samples: ArrayLike) -> NDArray[np.float64]:
        """Add samples; returns the de-noised samples that are now final, shape (count, channels)."""
        a = _as_channels(samples)
        if a.shape[1] != self.channels:
            raise ValueError(f"expected {self.channels} channels, got {a.shape[1]}")
        n = a.shape[0]
        self._room(n)
        self._buf[self._filled : self._filled + n] = a
        self._filled += n
        self.received += n
        return self._windows()

    @property
    def due(self) -> int:
        """Samples still to come before the next window is complete (at least one): a caller that holds
        samples back may hand them over in one block when that many have come, and gets the same output
        at the same sample as pushing each one."""
        return max(self._next_start + self.window - self.received, 1)

    def _room(self, n: int) -> None:
        """Make room for ``n`` more samples: drop those no future window (nor flush) can reach, and grow
        the buffer if that is not enough."""
        if self._filled + n <= self._buf.shape[0]:
            return
        keep = min(self._next_start, self.received - self.window) if self.received > self.window else 0
        drop = max(keep - self._base, 0)
        left = self._filled - drop
        buf = self._buf
        if left + n > buf.shape[0]:
            buf = np.empty((2 * (left + n), self.channels))
        buf[:left] = self._buf[drop : self._filled]
        self._buf = buf
        self._filled = left
        self._base += drop

    def _windows(self) -> NDArray[np.float64]:
        """De-noise every window the samples received complete; their final samples, in order."""
        blocks = []
        while self._next_start + self.window <= self.received:
            lo = self._next_start - self._base
            win = self._fn(self._buf[lo : lo + self.window])
            first = self.emitted - self._next_start  # 0 for the first window
            blocks.append(win[first : self.window - self.guard])
            self.emitted = self._next_start + self.window - self.guard
            self._next_start += self.hop
        if not blocks:
            return self._none
        return blocks[0] if len(blocks) == 1 else np.concatenate(blocks)

    def flush(self) -> NDArray[np.float64]:
        """End of data: de-noise and return every sample not yet output."""
        left = self.received - self.emitted
        if left == 0:
            return self._none
        span = min(self.window, self.received)
        win = self._fn(self._buf[self._filled - span : self._filled])
        self.emitted = self.received
        return win[span - left :]
