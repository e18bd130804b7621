"""The logger's status line: frame rate per device, decoder errors, the GPS fix, solutions and file size.

``Status.line`` is called about once a second with running totals and turns them into rates over the
time since the previous call, so a late call still shows the true rate.
"""

from __future__ import annotations

from dataclasses import dataclass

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

    def line(self, t: float, devices: dict[str, DeviceState], fix: str, solutions: int, size: int) -> str:
        """One status line at ``t`` (s) for ``devices``' totals, the ``fix`` text, the number of
        solutions so far and the capture's ``size`` (bytes)."""
        dt = max(t - self._t, 1e-9)
        parts = []
        for name, d in devices.items():
            rate = (d.frames - self._frames.get(name, 0)) / dt
            self._frames[name] = d.frames
            state = "" if d.state == "ok" else f" {d.state.upper()}"
            errors = f" err {d.errors}" if d.errors else ""
            parts.append(f"{name} {rate:.1f} Hz{errors}{state}")
        self._t = t
        parts.append(f"fix {fix}")
        if solutions:
            parts.append(f"nav {solutions}")
        parts.append(size_text(size))
        return " | ".join(parts)
