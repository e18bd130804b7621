"""A simulated drive into the live recorder's step functions, in arrival order as the port readers would
queue it: each serial read (``Recorder.raw``) and CAN message (``Recorder.can``), the navigator stepped
after each as the logger's loop does, then ``finish``."""

from __future__ import annotations

from collections.abc import Sequence

import can

from firmware_sim.streams import Drive
from tools.logger.recorder import Recorder


def play(rec: Recorder, d: Drive, bus: Sequence[tuple[float, can.Message]] | None = None) -> None:
    """Drive ``d``'s serial streams and ``bus`` (default: the drive's own) through ``rec``."""
    reads = ((t, 0, name, data) for name, schedule in d.streams.items() for t, data in schedule)
    messages = ((t, 1, "can", msg) for t, msg in (d.bus if bus is None else bus))
    step = (rec.raw, rec.can)
    for t, kind, name, payload in sorted([*reads, *messages], key=lambda e: (e[0], e[1])):
        if kind:
            step[kind](t, payload)
        else:
            step[kind](name, t, payload)
        rec.fuse(t)
    rec.finish()
