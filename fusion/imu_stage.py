"""The de-noising IMU stage in front of the INS (``fusion.navigator.ImuStage``): sliding-window de-noising.

``DenoisingStage.push(t, accel, gyro)`` takes each IMU sample (sensor axes, m/s^2 and rad/s) and returns
the samples that ``fusion.sliding.SlidingDenoiser`` has made final, each with its own time ``t``: the INS
integrates them at their true times, only later. The navigator keeps GPS and compass measurements queued
until the INS time reaches theirs, so the whole solution lags by the de-noiser's latency (worst case
``latency`` s: 0.31 s with the live window at 100 Hz) and nothing else changes. ``flush`` at the end of
the data returns the rest. The output equals ``fusion.sliding.denoise_windows`` over the whole recording.

``raw`` channels pass through as they came (delayed with the rest, so every sample keeps its time):
``tilt_gyros`` names the two gyros that sense roll and pitch. A de-noising error on those tilts the INS,
and gravity then leaks into the horizontal channels with nothing to correct it while GPS is out. The
yaw gyro's error is corrected by the compass, and an accelerometer's only integrates into velocity.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusion.sliding import GUARD, HOP, WINDOW, SlidingDenoiser

Array = NDArray[np.float64]
# t (s), accel (m/s^2), gyro (rad/s): lists of three floats each. Any until the navigator's ImuStage
# protocol, which says arrays, says what its INS takes (ArrayLike).
Sample = tuple[float, Any, Any]


def tilt_gyros(mount: ArrayLike) -> tuple[int, int]:
    """The columns (3-5: gyro x, y, z in sensor axes) of the two gyros that sense roll and pitch, for
    an IMU mounted by ``mount`` (C_s^b, sensor -> body): all but the one most aligned with body z."""
    m = np.asarray(mount, dtype=np.float64)
    yaw = int(np.argmax(np.abs(m[2])))
    a, b = (i for i in range(3) if i != yaw)
    return 3 + a, 3 + b


class DenoisingStage:
    """De-noises accel and gyro (six channels) by ``method`` (``fusion.denoise``) in live sliding windows.

    ``rate``: the IMU's output rate (Hz), for ``latency`` in seconds; ``window``, ``hop``, ``guard`` and
    ``options`` go to ``SlidingDenoiser``; ``raw``: columns (0-2 accel, 3-5 gyro) passed through as they
    came (module docstring).
    """

    def __init__(self, method: str = "eitf", rate: float = 100.0, window: int = WINDOW, hop: int = HOP,
                 guard: int = GUARD, options: Mapping[str, float] | None = None,
                 raw: Sequence[int] = ()) -> None:
        if any(not 0 <= c < 6 for c in raw):
            raise ValueError(f"raw channels are columns 0-5; got {list(raw)}")
        self.raw = tuple(raw)
        self._raw = list(self.raw)  # as an index, made once
        self._denoised = [c for c in range(6) if c not in self.raw]
        self.denoiser = SlidingDenoiser(len(self._denoised), method, window, hop, guard, options)
        self.rate = rate
        self._times: deque[float] = deque()  # times of the samples pushed and not yet returned
        self._held: deque[list[float]] = deque()  # the raw channels of those samples

    @property
    def latency(self) -> float:
        """Worst-case delay (s) the stage adds to a sample, once the first window has filled."""
        return self.denoiser.latency / self.rate

    def push(self, t: float, accel: tuple[float, float, float], gyro: tuple[float, float, float]
             ) -> list[Sample]:
        """One sample in; the samples now final out, as (t, accel, gyro), oldest first."""
        self._times.append(t)
        row: tuple[float, ...] = (*accel, *gyro)
        if self.raw:
            self._held.append([row[c] for c in self._raw])
            row = tuple([row[c] for c in self._denoised])
        values = self.denoiser.push_one(row)
        return self._out(values) if len(values) else []

    def flush(self) -> list[Sample]:
        """End of the data: every sample still held, de-noised."""
        return self._out(self.denoiser.flush())

    def _out(self, values: Array) -> list[Sample]:
        times = self._times
        if self.raw and len(values):
            full = np.empty((values.shape[0], 6))
            full[:, self._denoised] = values
            full[:, self._raw] = [self._held.popleft() for _ in range(values.shape[0])]
            values = full
        # Python floats, not rows of the array: the INS's epoch buffer unpacks each sample's values, and
        # numpy scalars made one by one from array rows cost about four times as much there (same values).
        return [(times.popleft(), row[:3], row[3:]) for row in values.tolist()]
