"""The host clock against GPS time, from the receiver's fixes, so that two vehicles' captures line up.

Each GPS frame with a UTC time (``GpsFrame.utc``) pairs the receiver's time of that epoch with the
capture-clock stamp of the frame's first byte. ``drivers.clock.DeviceClock`` fits the two online (rate by
least squares, offset along the lower envelope of the arrivals, so a late read does not pull it late);
from the fit:

- ``offset_s``: the capture's POSIX time minus GPS (UTC) time at the epoch, i.e. how far the host clock
  this capture is written in is ahead of GPS time. It includes the receiver's output latency (the epoch's
  message leaves the receiver some milliseconds after the epoch; the same receiver model has the same
  latency, so two vehicles' captures line up to its spread);
- ``drift_ppm``: how much faster the capture clock (the host's monotonic clock) runs than GPS time, in
  parts per million.

The capture's POSIX time is ``origin_ns`` (the host's POSIX clock when the capture opened) plus the
monotonic clock since: a step of the system clock during the run does not move it.

``clock_sync`` notes whether chrony or a PPS source is present on the host; nothing depends on it.
"""

from __future__ import annotations

import glob
import shutil
from pathlib import Path
from typing import Any

from drivers.clock import DeviceClock
from drivers.frames import GpsFrame

TOPIC = "/time/gps"
SCHEMA_NAME = "navhil.GpsTime"
SCHEMA = {
    "type": "object", "title": "navhil GPS time: the capture's clock against the receiver's UTC",
    "properties": {
        "device": {"type": "string", "description": "the receiver"},
        "utc": {"type": "number", "description": "the fix's UTC time, POSIX s"},
        "host_posix": {"type": "number", "description": "the capture's POSIX time of its first byte, s"},
        "raw_offset_s": {"type": "number", "description": "host_posix - utc of this fix, s"},
        "offset_s": {"type": "number", "description": "the fitted host - GPS offset at this fix, s"},
        "drift_ppm": {"type": "number", "description": "host clock rate against GPS - 1, ppm"},
        "fixes": {"type": "integer", "description": "fixes in the fit so far"},
        "mode": {"type": "string", "description": "the receiver's fix mode"},
    },
}
WINDOW = 3600  # fixes in the fit: an hour at 1 Hz


class GpsTime:
    """The online fit of the capture clock against the fixes' UTC; ``add`` gives one ``/time/gps``
    message per fix that carries a date."""

    def __init__(self, origin_ns: int) -> None:
        self.origin_ns = origin_ns
        self.clock = DeviceClock(window=WINDOW, refit=1)  # an estimate at every fix
        self.fixes = 0
        self.first: dict[str, Any] | None = None
        self.last: dict[str, Any] | None = None

    def add(self, f: GpsFrame) -> dict[str, Any] | None:
        if f.utc is None or f.t is None:
            return None
        self.clock.add(f.utc, f.t)
        self.fixes += 1
        base = self.origin_ns / 1e9 - f.utc  # the large parts cancel before the small ones are added
        msg = {"device": f.device, "utc": f.utc, "host_posix": self.origin_ns / 1e9 + f.t,
               "raw_offset_s": base + f.t, "offset_s": base + self.clock.to_gateway(f.utc),
               "drift_ppm": (self.clock.rate - 1.0) * 1e6, "fixes": self.fixes, "mode": f.mode}
        if self.first is None:
            self.first = msg
        self.last = msg
        return msg

    def summary(self) -> dict[str, Any] | None:
        """For the metadata: the latest estimate, the fixes it rests on and their span (None: no fix
        with a date yet)."""
        if self.last is None or self.first is None:
            return None
        return {"offset_s": self.last["offset_s"], "drift_ppm": self.last["drift_ppm"], "fixes": self.fixes,
                "first_utc": self.first["utc"], "last_utc": self.last["utc"], "device": self.last["device"]}


def clock_sync() -> dict[str, Any]:
    """What keeps this host's clock, where it can be seen without asking anything: chrony's run folder
    and its client, and PPS devices."""
    return {"chrony_running": Path("/run/chrony").is_dir(), "chronyc": shutil.which("chronyc"),
            "pps": sorted(glob.glob("/dev/pps*"))}
