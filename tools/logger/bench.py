"""The HIL bench (``navhil hil-test``): a capture replayed into the real logger, and what the logger
recorded compared with what was sent.

The capture's raw serial channels (``Capture.raw``, at the bauds in its metadata) are replayed with their
timing by ``hil.replay`` in a process of its own onto one pty per device, and its CAN channel (``/can/raw``)
onto an slcan adapter end of ``hil.canlink.SlcanHub``; ``navhil log --no-setup --method none`` runs as a
subprocess (``process.Logger``) on the pty paths and the hub's other end (a replay cannot answer the
logger's commands, so it records the devices as they are), writes a capture and is stopped with SIGINT.
``hil.timing`` then decodes both sides and compares them per device: frames sent, received, lost,
duplicated and altered (all three must be 0), and the arrival-time error of each frame's first byte
against the schedule (|logger's stamp - scheduled time|, us: p50, p99, max). A device whose replayed bytes
hold no frame at all tested nothing: that fails too (``problems``). CAN frames are compared by content;
their error is the logger's receive time (it stamps a frame when python-can returns it) against the
scheduled one.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from drivers import registry
from tools.errors import UserError
from tools.logger.config import FLAGS
from tools.logger.process import CAN_BITRATE, Logger

SETTLE = 0.5  # s after the replay's last byte before the logger is stopped: it has read everything
BAD = ("lost", "duplicated", "altered")


Schedules = dict[str, list[tuple[float, Any]]]


def schedules(capture: Path, duration: float | None = None, damage: list | None = None
              ) -> tuple[Schedules, dict[str, int]]:
    """The capture's raw channels as replay schedules (the first ``duration`` s of the capture when
    given): ``(t s, bytes)`` per serial device and ``(t s, can.Message)`` for ``can``; and the line rate
    of each (baud; bit/s for CAN)."""
    from tools.capture import CAN_DEVICE
    from tools.capture.codecs import can_message
    from tools.capture.reader import Capture

    out: dict[str, list[tuple[float, Any]]] = {}
    with Capture(capture) as c:
        for device in c.raw_devices():
            if device == CAN_DEVICE:
                out[device] = [(t, can_message(t, data)) for t, data in c.raw(device)]
            elif device in FLAGS:
                out[device] = [(t, data) for t, data in c.raw(device) if data]
        rates = {d: int(c.devices.get(d, {}).get("baud") or registry.get(d).baud) for d in out if d in FLAGS}
        if CAN_DEVICE in out:
            _, _, bitrate = str(c.devices.get(CAN_DEVICE, {}).get("bus", "")).partition("@")
            rates[CAN_DEVICE] = int(bitrate) if bitrate.isdigit() else CAN_BITRATE
        if damage is not None:
            damage.extend(c.damage())  # skipped, and told on stderr: the replay plays what verified
    out = {d: s for d, s in out.items() if s}
    if not out:
        raise UserError(f"{capture} has no raw channel to replay")
    if duration is not None:
        first = min(s[0][0] for s in out.values())
        out = {d: [(t, b) for t, b in s if t < first + duration] for d, s in out.items()}
    return out, rates


def replay_into_logger(plan: Mapping[str, Sequence[tuple[float, Any]]], rates: Mapping[str, int],
                       speed: float, workdir: Path, extra: Sequence[str] = ()
                       ) -> tuple[Any, dict[str, list[tuple[float, Any]]], str]:
    """Replay ``plan`` (device -> schedule, as ``schedules`` gives) at ``speed`` onto ptys (and an slcan
    hub) read by a ``navhil log`` subprocess (given ``extra`` options too: ``--split-duration 300`` records
    parts, read back as one drive); returns the replay's result (``hil.replay.ReplayResult``), what the
    logger recorded per device (its capture's raw channels, ``(t, bytes)`` or ``(t, can.Message)`` on the
    monotonic clock, the replay's) and the logger's stderr."""
    from hil import replay
    from hil.canlink import SlcanHub
    from hil.vserial import PtyPair
    from tools.capture import CAN_DEVICE
    from tools.capture.codecs import can_message
    from tools.capture.reader import Capture

    output = workdir / "replayed.mcap"
    serial = [d for d in plan if d != CAN_DEVICE]
    hub = SlcanHub(2) if CAN_DEVICE in plan else None
    ptys = {d: PtyPair() for d in serial}
    err_path = workdir / "logger.txt"
    try:
        with open(err_path, "w") as err:
            logger = Logger({d: p.path for d, p in ptys.items()}, rates, output,
                            ["--no-setup", "--method", "none", "--quiet", *extra], err,
                            can=hub.paths[0] if hub else None, bitrate=rates.get(CAN_DEVICE, CAN_BITRATE))
            try:
                logger.wait_recording()
                tracks: list[replay.Track] = [replay.SerialTrack(d, ptys[d].master, list(plan[d]), rates[d])
                                              for d in serial]
                if hub is not None:
                    tracks.append(replay.CanTrack(CAN_DEVICE, hub.bus_kwargs(1, rates[CAN_DEVICE]),
                                                  list(plan[CAN_DEVICE])))
                run = replay.start(tracks, speed=speed, lead=0.3)
                with run:
                    result = run.wait(None if run.end is None else run.end - time.monotonic() + 30.0)
                time.sleep(SETTLE)
                rc = logger.stop()
            finally:
                logger.kill()
        text = err_path.read_text()
        if rc != 0:
            last = text.strip().splitlines()[-1] if text.strip() else "no output"
            raise UserError(f"the logger failed (exit {rc}): {last}")
    finally:
        for p in ptys.values():
            p.close()
        if hub is not None:
            hub.close()
    with Capture(str(workdir / "replayed-*.mcap") if logger.split else output) as c:
        got = {d: list(c.raw(d)) for d in serial}
        if hub is not None:
            got[CAN_DEVICE] = [(t, can_message(t, data)) for t, data in c.raw(CAN_DEVICE)]
    return result, got, text


def compare(result: Any, got: Mapping[str, Sequence[tuple[float, Any]]],
            rates: Mapping[str, int]) -> dict[str, Any]:
    """``hil.timing.compare`` of what the replay sent (planned times) with what the logger recorded."""
    from hil import timing

    return timing.compare({d: result.schedule(d) for d in got}, got, rates)


NO_FRAMES = "no frames sent: its replayed bytes decode to nothing"


def problems(device: Mapping[str, Any]) -> list[str]:
    """What failed for one device of ``compare``'s report: frames lost, duplicated, altered, or none
    sent at all (a channel of bytes no decoder recognises tests nothing)."""
    out = [f"{device[k]} {k}" for k in BAD if device[k]]
    if not device["sent"]:
        out.append(NO_FRAMES)
    return out


def failed(report: Mapping[str, Any]) -> bool:
    """Whether any device lost, duplicated or altered a frame, or sent none."""
    return any(problems(d) for d in report["devices"].values())
