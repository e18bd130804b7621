"""KVH C100 compass engine firmware: heading output from simulated readings and the ``=r``/``=t``/``=b``
host commands, each answered with ``>`` (docs/devices.md#kvh-c100).

``=r,N``: N messages per minute (6, 60, 600 in the source: 0.1, 1, 10 Hz); any N up to 9999 is taken, but the
compass measures 10 times a second, so beyond 600 it repeats no reading and sends at most 10 Hz [ASSUMPTION];
0 stops the output. ``=t,0`` NMEA ``$HCHDM,ddd.d,M*hh`` (the rig's), ``=t,1`` KVH ``%ddd.d`` [ASSUMPTION,
docs/devices.md#kvh-sentences], ``=t,2``/``=t,3`` raw X/Y as ``xxxx,yyyy`` CR LF [ASSUMPTION,
docs/devices.md#kvh-sentences: the layout is unknown; here the horizontal field in counts of 1/1000 of its
magnitude, corrected = along the reported heading, uncorrected = the same before the residual deviation, which
is not separated in the readings, so both are alike]. ``=b,48``/``=b,96``: 4800 / 9600 baud after the ``>``,
which goes at the old rate [ASSUMPTION]. A command not understood gets no answer [ASSUMPTION: the source does
not say].

Rig defaults: NMEA at 600 per minute (10 Hz) and 4800 baud; the C100's own (UiS driver) are 60 per
minute, NMEA, 4800.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.frames import Frame, HeadingFrame, MessageFrame
from drivers.kvh import Decoder, encode
from drivers.kvh.sentences import ACK, PROPRIETARY
from firmware_sim.compass_model import CompassReadings
from firmware_sim.devices.base import Schedule, SimDevice

BAUD = 4800
RIG_RATE = 600  # messages per minute
MEASUREMENT_RATE = 10.0  # Hz (C100 technical manual)
XY_SCALE = 1000


class Kvh(SimDevice):
    """A C100 reporting ``readings`` (magnetic heading on the simulation clock)."""

    name = "kvh"

    def __init__(self, readings: CompassReadings, rate: int = RIG_RATE, output: str = "nmea",
                 baud: int = BAUD) -> None:
        super().__init__(baud, Decoder())
        self.readings = readings
        self.rate = rate  # messages per minute
        self.output_type = output

    @property
    def settings(self) -> dict[str, object]:
        return {"messages_per_minute": self.rate, "rate_hz": self._hz, "output": self.output_type,
                "baud": self.baud, "mode": "continuous" if self.rate else "off",
                "sentence": "$HCHDM" if self.output_type == "nmea" else self.output_type}

    @property
    def _hz(self) -> float:
        return min(self.rate / 60.0, MEASUREMENT_RATE)

    def _due(self, t0: float, t1: float) -> Schedule:
        if self.rate == 0:
            return []
        period = 1.0 / self._hz
        t = self.readings.t
        # Output epochs on the period's grid; each sends the latest reading at that instant.
        k0, k1 = math.ceil(t0 / period - 1e-9), math.ceil(t1 / period - 1e-9)
        out = []
        for k in range(max(k0, 0), k1):
            tk = k * period
            i = int(np.searchsorted(t, tk + 1e-9, side="right")) - 1
            if 0 <= i and tk <= t[-1] + 1e-9:
                out.append((float(tk), self.sentence(i)))
        return out

    def sentence(self, i: int) -> bytes:
        """What the compass sends for reading ``i`` in its current output type."""
        h = float(self.readings.heading[i])
        if self.output_type == "nmea":
            return encode(HeadingFrame("kvh", "HDM", None, h))
        if self.output_type == "kvh":
            return encode(HeadingFrame("kvh", PROPRIETARY, None, h))
        return f"{round(XY_SCALE * math.cos(h)):d},{round(XY_SCALE * math.sin(h)):d}\r\n".encode()

    def _command(self, frame: Frame, t: float) -> bytes:
        if not isinstance(frame, MessageFrame):
            return b""  # a heading sentence echoed back to the compass: nothing to answer
        if frame.kind == "=r":
            self.rate = int(frame.fields["messages_per_minute"])
        elif frame.kind == "=t":
            self.output_type = frame.fields["output"]
        elif frame.kind == "=b":
            self.baud = int(frame.fields["baud"])
        else:
            return b""
        return encode(MessageFrame("kvh", ACK, None))
