"""From a device's own time tags to the gateway clock.

A device counts time on its own oscillator (the IMU-440's packet counter, a GPS time of week); the
gateway stamps arrivals on its clock, late by a delay that is never negative and mostly small. The
mapping ``t_gateway = offset + rate * t_device`` is fitted online over a sliding window: ``rate`` by
least squares, ``offset`` along the lower envelope of the arrivals (the least-delayed ones), so read
jitter and bursts do not bias it late. A counter that wraps is followed with ``counter_step``.
"""

from __future__ import annotations

from collections import deque


def counter_step(last: int, value: int, modulus: int) -> int | None:
    """How far a counter that wraps at ``modulus`` went from ``last`` to ``value``: the forward step (0 is
    a repeat), or None when it went backwards by less than half the modulus, i.e. the device restarted
    and counts again from 0. The one rule the IMU-440 decoder and convert's retiming both use."""
    step = (value - last) % modulus
    return step if step < modulus // 2 else None


class DeviceClock:
    """Online fit of the gateway time of a device time tag (both in seconds)."""

    REFIT = 50  # arrivals between refits of the offset (a scan of the window)

    def __init__(self, window: int = 3000, refit: int = REFIT) -> None:
        """``window``: arrivals in the fit; ``refit``: arrivals between refits of the offset (1: at every
        arrival, as a 1 Hz GPS time can afford)."""
        self.window = window
        self.refit = refit
        self._offset: tuple[float, float] | None = None  # (rate, offset) of the last refit
        self._since_refit = 0
        self._pts: deque[tuple[float, float]] = deque()
        self._ref: tuple[float, float] | None = None  # origin of the sums, for precision
        self._sx = self._sy = self._sxx = self._sxy = 0.0

    def add(self, t_device: float, t_gateway: float) -> None:
        """One arrival: the device's tag and the gateway's stamp of the same message."""
        if self._ref is None:
            self._ref = (t_device, t_gateway)
        self._pts.append((t_device, t_gateway))
        self._sum(t_device, t_gateway, 1.0)
        if len(self._pts) > self.window:
            self._sum(*self._pts.popleft(), -1.0)
        self._since_refit += 1

    def _sum(self, d: float, g: float, sign: float) -> None:
        assert self._ref is not None, "add() sets the origin before the first sum"
        x, y = d - self._ref[0], g - self._ref[1]
        self._sx += sign * x
        self._sy += sign * y
        self._sxx += sign * x * x
        self._sxy += sign * x * y

    @property
    def rate(self) -> float:
        """Gateway seconds per device second (1 until ten arrivals are in)."""
        n = len(self._pts)
        den = n * self._sxx - self._sx * self._sx
        if n < 10 or den <= 0:
            return 1.0
        return (n * self._sxy - self._sx * self._sy) / den

    def to_gateway(self, t_device: float) -> float:
        """The gateway time at which the device's tag ``t_device`` happened (at least one ``add`` first)."""
        if not self._pts:
            raise ValueError("no arrivals yet to fit the device clock")
        if self._offset is None or self._since_refit >= self.refit:
            rate = self.rate
            self._offset = (rate, min(g - rate * d for d, g in self._pts))
            self._since_refit = 0
        rate, offset = self._offset
        return offset + rate * t_device
