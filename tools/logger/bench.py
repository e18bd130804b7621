"""A capture's raw channels as replay schedules, the way the HIL bench (``tools.bench``, ``navhil replay``
and ``navhil hil-test``) plays them: ``Capture.raw`` per serial device at the baud in the capture's
metadata, and ``/can/raw`` as python-can messages at the bus's bit rate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from drivers import registry
from tools.errors import UserError
from tools.logger.config import FLAGS
from tools.logger.process import CAN_BITRATE

Schedules = dict[str, list[tuple[float, Any]]]


def schedules(capture: Path, duration: float | None = None, damage: list | None = None
              ) -> tuple[Schedules, dict[str, int]]:
    """The capture's raw channels as replay schedules (the first ``duration`` s of the capture when
    given): ``(t s, bytes)`` per serial device and ``(t s, can.Message)`` for ``can``; and the line rate
    of each (baud; bit/s for CAN). ``damage`` gets the chunks that did not verify (skipped, and told on
    stderr: the replay plays what verified)."""
    from tools.capture import CAN_DEVICE
    from tools.capture.reader import Capture

    out: dict[str, list[tuple[float, Any]]] = {}
    with Capture(capture) as c:
        for device in c.raw_devices():
            if device == CAN_DEVICE:
                out[device], unreadable = _can_schedule(c.raw(device))
                if unreadable and damage is not None:
                    damage.append(unreadable)
            elif device in FLAGS:
                out[device] = [(t, data) for t, data in c.raw(device) if data]
        rates = {d: int(c.devices.get(d, {}).get("baud") or registry.get(d).baud) for d in out if d in FLAGS}
        if CAN_DEVICE in out:
            _, _, bitrate = str(c.devices.get(CAN_DEVICE, {}).get("bus", "")).partition("@")
            rates[CAN_DEVICE] = int(bitrate) if bitrate.isdigit() else CAN_BITRATE
        if damage is not None:
            damage.extend(c.damage())
    out = {d: s for d, s in out.items() if s}
    if not out:
        raise UserError(f"{capture} has no raw channel to replay")
    if duration is not None:
        first = min(s[0][0] for s in out.values())
        out = {d: [(t, b) for t, b in s if t < first + duration] for d, s in out.items()}
    return out, rates


def _can_schedule(raw: Any) -> tuple[list[tuple[float, Any]], dict[str, Any] | None]:
    """``/can/raw`` messages as (t, can.Message); text there that is no CAN frame cannot be sent and is
    left out, told as one damage entry (how many, and when), which is None when there was none."""
    from tools.capture.codecs import can_message_or_none

    out, bad = [], []
    for t, data in raw:
        msg = can_message_or_none(t, data)
        if msg is None:
            bad.append(t)
        else:
            out.append((t, msg))
    if not bad:
        return out, None
    return out, {"offset": None, "bytes": None, "reason": "text on /can/raw that is no CAN frame: not "
                 "replayed", "messages_lost": len(bad), "topics": {"/can/raw": len(bad)}, "start": bad[0],
                 "end": bad[-1]}
