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
    returns the rest. Output sample k is input sample k de-noised; ``emitted`` counts them. ``options``
    go to the de-noiser (``fusion.denoise.denoiser``).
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
        self._buf = np.empty((0, channels))  # samples from input index self._base on
        self._base = 0
        self._next_start = 0  # input index where the next window starts
        self.received = 0
        self.emitted = 0

    @property
    def latency(self) -> int:
        """Worst-case samples between a sample's arrival and its output (after the first window)."""
        return self.guard + self.hop - 1

    def push(self, samples: ArrayLike) -> NDArray[np.float64]:
        """Add samples; returns the de-noised samples that are now final, shape (count, channels)."""
        a = _as_channels(samples)
        if a.shape[1] != self.channels:
            raise ValueError(f"expected {self.channels} channels, got {a.shape[1]}")
        self._buf = np.concatenate((self._buf, a))
        self.received += a.shape[0]
        blocks = []
        while self._next_start + self.window <= self.received:
            lo = self._next_start - self._base
            win = self._fn(self._buf[lo : lo + self.window])
            first = self.emitted - self._next_start  # 0 for the first window
            blocks.append(win[first : self.window - self.guard])
            self.emitted = self._next_start + self.window - self.guard
            self._next_start += self.hop
        keep = min(self._next_start, self.received - self.window) if self.received > self.window else 0
        if keep > self._base:  # drop samples no future window (nor flush) can reach
            self._buf = self._buf[keep - self._base :]
            self._base = keep
        return np.concatenate(blocks) if blocks else np.empty((0, self.channels))

    def flush(self) -> NDArray[np.float64]:
        """End of data: de-noise and return every sample not yet output."""
        left = self.received - self.emitted
        if left == 0:
            return np.empty((0, self.channels))
        span = min(self.window, self.received)
        win = self._fn(self._buf[self._buf.shape[0] - span :])
        self.emitted = self.received
        return win[span - left :]
