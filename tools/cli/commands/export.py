"""``navhil export FILE.mcap --topic T --csv [-o OUT.csv]``: one channel of a capture (or of a split drive's
parts, a folder or a glob, as one) as a table for spreadsheets and pandas (columns as
``tools.capture.export`` names them). Exit 1 when the capture is truncated (the rows up to where it ends
are written)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tools.capture import drive
from tools.capture.atomic import check_output, replacing
from tools.capture.export import export_csv
from tools.capture.reader import Capture
from tools.errors import UserError

EXIT_INCOMPLETE = 1  # written, but from a capture cut short


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="one channel of a capture as CSV (spreadsheets, pandas)")
    p.add_argument("file", help="the capture (.mcap), or a split drive's parts: a folder or a glob")
    p.add_argument("--topic", required=True, help="the channel, e.g. /imu, /gps/fix, /imu440/raw")
    fmt = p.add_mutually_exclusive_group(required=True)
    fmt.add_argument("--csv", action="store_true", help="comma-separated values with a header row")
    p.add_argument("-o", "--output", default="-", help="file to write (default: stdout)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.output != "-":
        check_output(args.output, drive.parts(args.file), "CSV")
    with Capture(args.file) as c:
        complete = c.complete
    if args.output == "-":
        n = export_csv(args.file, args.topic, sys.stdout)
    else:
        out = Path(args.output)
        try:
            with replacing(out, drive.parts(args.file)) as part, open(part, "w", newline="") as f:
                n = export_csv(args.file, args.topic, f)
        except OSError as e:
            raise UserError(f"cannot write {out}: {e.strerror}") from None
    print(f"exported {n} rows of {args.topic}", file=sys.stderr)
    if not complete:
        print(f"navhil export: warning: {args.file} is truncated (no MCAP summary): exported the rows up to "
              "where it ends", file=sys.stderr)
        return EXIT_INCOMPLETE
    return 0
