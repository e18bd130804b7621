"""The logger's status: frame rate per device, decoder errors, the GPS fix, solutions and file size, as
one line (stderr, the journal) or as one JSON object (``--status-file``).

``Status.line`` and ``Status.record`` are called with running totals and turn them into rates over the
time since the previous call, so a late call still shows the true rate; each consumer keeps a ``Status``
of its own, so a line a minute and a file each second both show their own interval's rates.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from drivers.stream import DecoderStats


@dataclass(frozen=True)
class DeviceState:
    """Running totals of one device: frames decoded, decoder errors, and the port's state
    (``ok``, ``lost``, ``silent`` when it never answered nor streamed)."""

    frames: int
    errors: int
    state: str = "ok"


def decoder_errors(stats: DecoderStats) -> int:
    """Checksum failures, malformed packets and packets the device's counter says were lost."""
    bad = sum(n for k, n in stats.counters.items() if k.startswith("bad_") or k == "packets_lost")
    return stats.checksum_errors + bad


def size_text(n: int) -> str:
    for unit, scale in (("GB", 1 << 30), ("MB", 1 << 20), ("kB", 1 << 10)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


class Status:
    """Rates from successive totals."""

    def __init__(self, t0: float) -> None:
        self._t = t0
        self._frames: dict[str, int] = {}

    def rates(self, t: float, devices: dict[str, DeviceState]) -> dict[str, float]:
        """Frames per second of each device since the previous call (or the start)."""
        dt = max(t - self._t, 1e-9)
        out = {}
        for name, d in devices.items():
            out[name] = (d.frames - self._frames.get(name, 0)) / dt
            self._frames[name] = d.frames
        self._t = t
        return out

    def line(self, t: float, devices: dict[str, DeviceState], fix: str, solutions: int, size: int) -> str:
        """One status line at ``t`` (s) for ``devices``' totals, the ``fix`` text, the number of
        solutions so far and the capture's ``size`` (bytes)."""
        parts = []
        for name, rate in self.rates(t, devices).items():
            d = devices[name]
            state = "" if d.state == "ok" else f" {d.state.upper()}"
            errors = f" err {d.errors}" if d.errors else ""
            parts.append(f"{name} {rate:.1f} Hz{errors}{state}")
        parts.append(f"fix {fix}")
        if solutions:
            parts.append(f"nav {solutions}")
        parts.append(size_text(size))
        return " | ".join(parts)

    def record(self, t: float, devices: dict[str, DeviceState], fix: str, solutions: int,
               extra: Mapping[str, Any]) -> dict[str, Any]:
        """The status at ``t`` (s) as one JSON-able object: per device its rate (Hz), frames, errors and
        state; the fix, the solutions, and ``extra`` (file, sizes, free space, uptime ...)."""
        rates = self.rates(t, devices)
        return {**extra,
                "devices": {n: {"rate_hz": round(rates[n], 3), "frames": d.frames, "errors": d.errors,
                                "state": d.state} for n, d in devices.items()},
                "fix": fix, "solutions": solutions}
