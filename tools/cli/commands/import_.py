"""``navhil import DATASET PATH -o capture.mcap [--seed N]``: a public real drive as a capture, laid out as
``navhil simulate`` writes one.

DATASET is ``rtklibexplorer`` (PATH: the drive_0708 folder; a copy is in tests/data) or ``wid`` (PATH: one
WID car trial folder, ``trialNN``). The real IMU goes in as IMU-440 S1 bytes, the GPS (#20) and compass
($HCHDM) are synthesised from the reference, which is also the truth (``/truth/*``, at its own rate); the
metadata says exactly what was synthesised (``firmware_sim.importers``).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from tools.capture.simulated import write_capture
from tools.cli.arguments import SEED
from tools.errors import UserError

LOADERS = ("rtklibexplorer", "wid")  # modules of firmware_sim.importers, each with load(path, seed)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("import", help="a public real drive (rtklibexplorer, wid) as a capture")
    p.add_argument("dataset", help=f"one of: {', '.join(LOADERS)}")
    p.add_argument("path", help="the dataset's folder (rtklibexplorer drive_0708, or a WID trialNN)")
    p.add_argument("-o", "--output", required=True, help="the capture (.mcap) to write")
    p.add_argument("--seed", type=SEED, default=0, help="draws of the synthesised GPS and compass errors")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.dataset not in LOADERS:
        raise UserError(f"unknown dataset {args.dataset!r} (known: {', '.join(LOADERS)})")
    # Imported here: the importers' numerics (scipy) would slow the start-up of every navhil command.
    from firmware_sim.importers.reference import DatasetError

    load = importlib.import_module(f"firmware_sim.importers.{args.dataset}").load
    try:
        d = load(args.path, seed=args.seed)
    except (DatasetError, OSError) as e:
        raise UserError(str(e)) from None
    path = write_capture(d, args.output, truth_rate=None, progress=not args.no_progress)
    print(f"wrote {path}: {d.metadata['source']}, {d.metadata['duration']:.0f} s", file=sys.stderr)
    if "warning" in d.metadata:
        print(f"navhil import: warning: {d.metadata['warning']}", file=sys.stderr)
    return 0
