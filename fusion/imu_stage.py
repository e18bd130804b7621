"""The de-noising IMU stage in front of the INS (``fusion.navigator.ImuStage``): sliding-window de-noising.

``DenoisingStage.push(t, accel, gyro)`` takes each IMU sample (sensor axes, m/s^2 and rad/s) and returns
the samples that ``fusion.sliding.SlidingDenoiser`` has made final, each with its own time ``t``: the INS
integrates them at their true times, only later. The navigator keeps GPS and compass measurements queued
until the INS time reaches theirs, so the whole solution lags by the de-noiser's latency (worst case
``latency`` s: 0.31 s with the live window at 100 Hz) and nothing else changes. ``flush`` at the end of
the data returns the rest. The output equals ``fusion.sliding.denoise_windows`` over the whole recording.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from fusion.sliding import GUARD, HOP, WINDOW, SlidingDenoiser

Array = NDArray[np.float64]


class DenoisingStage:
    """De-noises accel and gyro (six channels) by ``method`` (``fusion.denoise``) in live sliding windows.

    ``rate``: the IMU's output rate (Hz), for ``latency`` in seconds; ``window``, ``hop``, ``guard`` and
    ``options`` go to ``SlidingDenoiser``.
    """

    def __init__(self, method: str = "eitf", rate: float = 100.0, window: int = WINDOW, hop: int = HOP,
                 guard: int = GUARD, options: Mapping[str, float] | None = None) -> None:
        self.denoiser = SlidingDenoiser(6, method, window, hop, guard, options)
        self.rate = rate
        self._times: deque[float] = deque()  # times of the samples pushed and not yet returned

    @property
    def latency(self) -> float:
        """Worst-case delay (s) the stage adds to a sample, once the first window has filled."""
        return self.denoiser.latency / self.rate

    def push(self, t: float, accel: tuple[float, float, float], gyro: tuple[float, float, float]
             ) -> list[tuple[float, Array, Array]]:
        """One sample in; the samples now final out, as (t, accel, gyro), oldest first."""
        self._times.append(t)
        return self._out(self.denoiser.push(np.array([(*accel, *gyro)])))

    def flush(self) -> list[tuple[float, Array, Array]]:
        """End of the data: every sample still held, de-noised."""
        return self._out(self.denoiser.flush())

    def _out(self, values: Array) -> list[tuple[float, Array, Array]]:
        times = self._times
        return [(times.popleft(), row[:3], row[3:]) for row in values]
