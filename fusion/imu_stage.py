"""The de-noising IMU stage in front of the INS (``fusion.navigator.ImuStage``): sliding-window de-noising.

``DenoisingStage.push(t, accel, gyro)`` takes each IMU sample (sensor axes, m/s^2 and rad/s), and
``push_rows`` a block of them as rows; each returns the samples that ``fusion.sliding.SlidingDenoiser``
has made final, each with its own time ``t``: the INS integrates them at their true times, only later.
The navigator keeps GPS and compass measurements queued until the INS time reaches theirs, so the whole
solution lags by the de-noiser's latency (worst case ``latency`` s: 0.31 s with the live window at
100 Hz) and nothing else changes. ``flush`` at the end of the data returns the rest. The output equals
``fusion.sliding.denoise_windows`` over the whole recording.

``raw`` channels pass through as they came (delayed with the rest, so every sample keeps its time):
``tilt_gyros`` names the two gyros that sense roll and pitch. A de-noising error on those tilts the INS,
and gravity then leaks into the horizontal channels with nothing to correct it while GPS is out. The
yaw gyro's error is corrected by the compass, and an accelerometer's only integrates into velocity.
"""

from __future__ import annotations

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

    Two doors, one path: ``push`` takes one sample (the live logger's), ``push_rows`` a block of rows
    (a batch run's samples between two aiding frames). Samples wait, single ones in a list and blocks in
    the stage's rows, until they complete the de-noiser's next window (``SlidingDenoiser.due``: every
    ``hop`` samples once the first window has filled) and go in then as one block, so a sample costs a
    list append and a block one row copy, not numpy calls of their own; the output, and the sample at
    which it comes, are those of handing each sample over at once.
    """

    def __init__(self, method: str = "eitf", rate: float = 100.0, window: int = WINDOW, hop: int = HOP,
                 guard: int = GUARD, options: Mapping[str, float] | None = None,
                 raw: Sequence[int] = ()) -> None:
        if any(not 0 <= c < 6 for c in raw):
            raise ValueError(f"raw channels are columns 0-5; got {list(raw)}")
        self.raw = tuple(raw)
        denoised = [c for c in range(6) if c not in self.raw]
        self.denoiser = SlidingDenoiser(len(denoised), method, window, hop, guard, options)
        self.rate = rate
        # the de-noised columns of a row (t, accel, gyro): a slice when they are all six (no copy)
        self._in: slice | list[int] = slice(1, 7) if not self.raw else [1 + c for c in denoised]
        self._pending: list[float] = []  # single samples not yet in _rows, row after row
        # the rows taken in, from the oldest not yet out (index _first) to _last: an output row is its
        # input row with the de-noised channels put in, so times and raw channels need no bookkeeping.
        # Rows from _fed on wait for the de-noiser until they complete its next window (_left more rows).
        self._rows = np.empty((2 * window, 7))
        self._first = self._fed = self._last = 0
        self._left = self.denoiser.due
        self._nothing = np.empty((0, 7))
        self._nothing.flags.writeable = False  # returned whenever nothing became final

    @property
    def latency(self) -> float:
        """Worst-case delay (s) the stage adds to a sample, once the first window has filled."""
        return self.denoiser.latency / self.rate

    @property
    def due(self) -> int:
        """Samples still to come, one by one or in blocks, before the next ones come out (at least one)."""
        return self._left - len(self._pending) // 7

    def push(self, t: float, accel: tuple[float, float, float], gyro: tuple[float, float, float]
             ) -> list[Sample]:
        """One sample in; the samples now final out, as (t, accel, gyro), oldest first."""
        pending = self._pending
        pending.extend((t, *accel, *gyro))
        if len(pending) < 7 * self._left:
            return []
        return _samples(self._block(self._take_pending()))

    def push_rows(self, rows: Array) -> Array:
        """Samples in as rows (t s, accel, gyro: float64[n, 7], time order); the samples now final out as
        rows of the same layout, oldest first (none: zero rows)."""
        if self._pending:
            rows = np.concatenate((self._take_pending(), rows))
        return self._block(rows)

    def flush(self) -> list[Sample]:
        """End of the data: every sample still held, de-noised."""
        out = [self._block(self._take_pending())] if self._pending else []
        if self._last > self._fed:  # fewer than a window's due: they complete none
            out.append(self._joined(self.denoiser.push(self._rows[self._fed : self._last, self._in])))
            self._fed = self._last
        out.append(self._joined(self.denoiser.flush()))
        return [s for block in out for s in _samples(block)]

    def _take_pending(self) -> Array:
        rows = np.array(self._pending, dtype=np.float64).reshape(-1, 7)
        self._pending = []
        return rows

    def _block(self, rows: Array) -> Array:
        """Rows in; through the de-noiser once they complete its next window; the rows that became final."""
        n = rows.shape[0]
        if self._last + n > self._rows.shape[0]:  # drop the rows already out, grow if that is not enough
            kept = self._last - self._first
            buf = self._rows if kept + n <= self._rows.shape[0] else np.empty((2 * (kept + n), 7))
            buf[:kept] = self._rows[self._first : self._last]
            self._rows, self._fed, self._last = buf, self._fed - self._first, kept
            self._first = 0
        self._rows[self._last : self._last + n] = rows
        self._last += n
        if n < self._left:
            self._left -= n
            return self._nothing
        values = self.denoiser.push(self._rows[self._fed : self._last, self._in])
        self._fed = self._last
        self._left = self.denoiser.due
        return self._joined(values)

    def _joined(self, values: Array) -> Array:
        """The oldest rows not yet out with their de-noised ``values`` put in; those rows now out."""
        n = values.shape[0]
        out = self._rows[self._first : self._first + n].copy()
        out[:, self._in] = values
        self._first += n
        return out


def _samples(rows: Array) -> list[Sample]:
    # Python floats, not rows of the array: the INS's epoch buffer unpacks each sample's values, and
    # numpy scalars made one by one from array rows cost about four times as much there (same values).
    return list(zip(rows[:, 0].tolist(), rows[:, 1:4].tolist(), rows[:, 4:7].tolist(), strict=True))
