"""``navhil plot FILE.mcap -o DIR``: PNGs of a capture, or of a split drive's parts (a folder or a glob)
as one (``tools.cli.plots``): the track (GPS fixes, fused solution, truth) in a local east/north frame,
the horizontal errors against the truth where the capture has one, and the IMU channels. Needs
matplotlib (a dev dependency). Exit 1 when the capture is truncated (what it holds up to where it ends is
drawn)."""

from __future__ import annotations

import argparse
import sys

from tools.cli.plots import check_folder, plot, pyplot

EXIT_INCOMPLETE = 1  # drawn, but from a capture cut short


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="PNGs of a capture: track, errors against truth, IMU channels")
    p.add_argument("file", help="the capture (.mcap), or a split drive's parts: a folder or a glob")
    p.add_argument("-o", "--output", required=True, help="directory for the PNGs (made if missing)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    pyplot()
    check_folder(args.output, "-o")
    written, complete = plot(args.file, args.output)
    print("wrote " + ", ".join(str(p) for p in written), file=sys.stderr)
    if not complete:
        print(f"navhil plot: warning: {args.file} is truncated (no MCAP summary): plotted what it holds "
              "up to where it ends", file=sys.stderr)
        return EXIT_INCOMPLETE
    return 0
