"""What the KVH C100 compass says and is told (docs/devices.md#kvh-c100).

Compass -> host: NMEA-0183 heading sentences (KVH TracVision manuals' conventions: talker ``HC``, heading
in degrees with tenths, zero-padded to three integer digits), the one-character ``>`` acknowledgement of a
command (UiS Subsea C100 driver), and the proprietary ``%ddd.d`` of output type 1 (an assumption: the
C100's own layout was not found, see docs/devices.md#kvh-sentences).

Host -> compass: ``=<letter>,<number>`` lines ending in CR (UiS Subsea C100 driver).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

TALKER = "HC"  # "heading compass", what KVH compasses send
HEADING_RESOLUTION = 0.1  # deg, the tenths every source prints
DEG = math.pi / 180.0


@dataclass(frozen=True)
class Sentence:
    """An NMEA heading sentence: its formatter (the frame's ``kind``), whether the heading is true, the
    unit letter that follows the heading (``None`` for HDG) and how many fields follow the address."""

    kind: str
    true: bool
    unit: str | None
    n_fields: int


SENTENCES = {s.kind: s for s in (
    Sentence("HDM", False, "M", 2),  # $HCHDM,ddd.d,M*hh  magnetic heading
    Sentence("HDT", True, "T", 2),  # $HCHDT,ddd.d,T*hh  true heading (with GPS input only)
    # $HCHDG,ddd.d,dev,E|W,var,E|W*hh  sensor heading with deviation and variation, any of them empty
    Sentence("HDG", False, None, 5),
)}

# How numbers are spelled when a frame carries no spelling of its own: (integer digits, zero-padded
# to at least that many; decimals).
HEADING_SPELLING = (3, 1)
ANGLE_SPELLING = (1, 1)  # HDG deviation and variation, as NMEA prints x.x


@dataclass(frozen=True)
class Command:
    """A host command ``=<letter>,<code>`` CR: the frame ``kind`` (``=b``), the name of its one field and
    the wire codes with the value each stands for (``None``: the code is the value)."""

    kind: str
    field: str
    codes: Mapping[int, Any] | None


COMMANDS = {c.kind: c for c in (
    Command("=b", "baud", {48: 4800, 96: 9600}),  # line rate in bit/s
    Command("=t", "output", {0: "nmea", 1: "kvh", 2: "xy-corrected", 3: "xy-uncorrected"}),
    Command("=r", "messages_per_minute", None),  # 6, 60, 600: 0.1, 1 and 10 Hz
)}
COMMAND_END = b"\r"
ACK = ">"  # the compass's whole answer to a good command
PROPRIETARY = "%"  # %ddd.d (unverified layout, output type 1)
