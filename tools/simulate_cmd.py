"""``navhil simulate SCENARIO -o capture.mcap [--seed N] [--duration S]``: a simulated drive as a capture.

The scenario (a shipped name such as ``suburban``, or a TOML file) goes through the trajectory, the sensor
error models and the simulated firmware of the three devices (``firmware_sim.streams``). The capture holds
what a logger on the rig would have recorded: one raw message per device write (log time = its first
byte), the channels the drivers decode from those bytes, and the truth (``/truth/*``) at 10 Hz, with the
metadata of what was simulated. Time 0 is the scenario's start UTC.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from drivers import registry
from drivers.frames import SolutionFrame
from tools.capture import CaptureWriter
from tools.errors import UserError

if TYPE_CHECKING:
    from firmware_sim.streams import Drive

TRUTH_RATE = 10.0  # Hz written to /truth/*


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="a simulated drive (scenario) as a capture: raw, decoded and truth")
    p.add_argument("scenario", help="a shipped scenario (suburban, urban-ring) or a scenario TOML file")
    p.add_argument("-o", "--output", required=True, help="the capture (.mcap) to write")
    p.add_argument("--seed", type=int, default=0, help="which simulated units (sensor errors; default 0)")
    p.add_argument("--duration", type=float, default=None, help="only the first S seconds of the drive")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise UserError("--duration must be a positive number of seconds")
    # Imported here: the simulation's models (scipy) would slow the start-up of every navhil command.
    from firmware_sim.segments import ScenarioError
    from firmware_sim.streams import drive

    try:
        d = drive(args.scenario, seed=args.seed, duration=args.duration)
    except (ScenarioError, ValueError) as e:
        raise UserError(str(e)) from None
    path = write_capture(d, args.output, progress=not args.no_progress)
    print(f"wrote {path}: {d.metadata['source']}, {d.metadata['duration']:.0f} s, "
          + ", ".join(f"{n} {len(s)} writes" for n, s in d.streams.items()), file=sys.stderr)
    return 0


def write_capture(d: Drive, output: str | Path, truth_rate: float | None = TRUTH_RATE,
                  progress: bool = False) -> Path:
    """Write drive ``d`` as the capture ``output``: raw channels, decoded channels, truth (every row of
    ``d.truth`` thinned to ``truth_rate`` Hz; all rows when None or when they are sparser) and metadata.
    A capture that fails half-way leaves nothing behind."""
    devices = {name: {**info, "port": "simulated"} for name, info in d.devices.items()}
    meta = {**d.metadata, "devices": devices}
    w = CaptureWriter(output, meta, origin_ns=round(d.utc0 * 1e9))
    try:
        total = sum(len(s) for s in d.streams.values())
        with tqdm(total=total, unit="write", disable=not progress, desc="capture") as bar:
            for name, schedule in d.streams.items():
                dec = registry.get(name).decoder(d.devices[name]["baud"])
                for t, data in schedule:
                    w.raw(name, t, data)
                    w.frames(dec.feed(data, t))
                w.frames(dec.finish())
                bar.update(len(schedule))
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
