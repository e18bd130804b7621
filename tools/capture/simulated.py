"""A drive of ``firmware_sim`` (a simulated scenario, or a public real drive brought in by
``firmware_sim.importers``) as a capture, laid out as a logger on the rig would have recorded it: one
raw message per device write (log time = its first byte), the vehicle bus's frames on ``/can/raw`` (the
wheel speed, decoded by the J1939 decoder as the logger does), the channels the drivers decode from those
bytes, the truth (``/truth/*``) and the metadata of what was simulated. Time 0 is the drive's start UTC.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from drivers import j1939, registry
from drivers.frames import SolutionFrame
from tools.capture.writer import CaptureWriter

if TYPE_CHECKING:
    from firmware_sim.streams import Drive

TRUTH_RATE = 10.0  # Hz written to /truth/*


def write_capture(d: Drive, output: str | Path, truth_rate: float | None = TRUTH_RATE,
                  progress: bool = False) -> Path:
    """Write drive ``d`` as the capture ``output``: raw channels, decoded channels, truth (every row of
    ``d.truth`` thinned to ``truth_rate`` Hz; all rows when None or when they are sparser) and metadata.
    A capture that fails half-way leaves nothing behind."""
    devices = {name: {**info, "port": "simulated"} for name, info in d.devices.items()}
    meta = {**d.metadata, "devices": devices}
    w = CaptureWriter(output, meta, origin_ns=round(d.utc0 * 1e9))
    try:
        total = sum(len(s) for s in d.streams.values()) + len(d.bus)
        with tqdm(total=total, unit="write", disable=not progress, desc="capture") as bar:
            for name, schedule in d.streams.items():
                dec = registry.get(name).batch_decoder(d.devices[name]["baud"])  # many reads at once
                w.raw_through(name, dec, ((t, None, data) for t, data in schedule))
                bar.update(len(schedule))
            if d.bus:
                dec = j1939.Decoder()
                for t, msg in d.bus:
                    w.can(t, msg)
                    w.frames(dec.feed_message(msg))
                w.frames(dec.finish())
                bar.update(len(d.bus))
        for s in _truth_frames(d.truth, truth_rate):
            w.frame(s)
    except BaseException:
        w.discard()
        raise
    return w.close()


def _truth_frames(truth: np.ndarray, rate: float | None) -> list[SolutionFrame]:
    step = 1
    if rate is not None and len(truth) > 1:
        step = max(1, round(1.0 / (rate * float(np.median(np.diff(truth["t"]))))))
    return [SolutionFrame("truth", "truth", float(r["t"]), float(r["lat"]), float(r["lon"]),
                          float(r["height"]), tuple(float(v) for v in r["vel_enu"]), float(r["roll"]),
                          float(r["pitch"]), float(r["heading"])) for r in truth[::step]]
