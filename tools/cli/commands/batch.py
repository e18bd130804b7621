"""``navhil batch DIR --run {convert,info,evaluate} [--scheduler ADDRESS]``: the same per-file work over
many files on Dask (``tools.capture.batch``), gathered into one table (one row a file) as CSV on stdout or
into ``--table``. Exit 1 when the work failed on some file (its row says why)."""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from tools.capture.atomic import check_output
from tools.capture.batch import CONNECT_TIMEOUT, RUNS, batch, check_scheduler, inputs
from tools.cli.arguments import number_arg
from tools.errors import UserError

EXIT_SOME_FAILED = 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("batch", help="convert / info / evaluate every file of a directory on Dask")
    p.add_argument("dir", help="directory of inputs (convert: dumps, logs, captures; info/evaluate: *.mcap)")
    p.add_argument("--run", required=True, choices=RUNS, dest="work", help="the per-file work")
    p.add_argument("-o", "--output", help="convert: directory for the captures (made if missing)")
    p.add_argument("--pattern", default=None, help="which files of DIR (glob; default: all for convert, "
                                                   "*.mcap otherwise)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="tcp://HOST:PORT of a running Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=number_arg(int), default=2,
                   help="local cluster: worker processes (default 2)")
    p.add_argument("--timeout", type=number_arg(), default=CONNECT_TIMEOUT,
                   help=f"s to reach the scheduler (default {CONNECT_TIMEOUT:g})")
    p.add_argument("--table", default=None,
                   help="write the table to this .csv or .json (default: CSV on stdout)")
    p.add_argument("--methods", default="kf,ukf", help="evaluate: comma-separated methods (default kf,ukf)")
    p.add_argument("--outage-length", type=number_arg(), default=45.0, help="evaluate: s of each GPS outage")
    p.add_argument("--outages", type=number_arg(int), default=8,
                   help="evaluate: outages per capture, placed where GPS was up before them")
    p.add_argument("--outage-starts", default=None, metavar="S,S,...",
                   help="evaluate: outage start times (s) instead of placing them")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.work == "convert" and not args.output:
        raise UserError("batch --run convert needs -o DIR for the captures")
    check_scheduler(args.scheduler)
    methods, starts = [m for m in args.methods.split(",") if m], None
    if args.work == "evaluate":  # the options every file would fail on, refused before the cluster starts
        from tools.cli.arguments import parse_methods, parse_starts

        methods = parse_methods(args.methods)
        if args.outage_starts is not None:
            starts = parse_starts(args.outage_starts, "--outage-starts")
    files = inputs(args.dir, args.pattern or ("*" if args.work == "convert" else "*.mcap"))
    if args.table is not None:
        check_output(args.table, files, what="table")
    options = {"out_dir": args.output, "methods": methods, "outage_length": args.outage_length,
               "outages": args.outages, "starts": starts}
    rows = batch(files, args.work, options, scheduler=args.scheduler, workers=args.workers,
                 timeout=args.timeout, progress=not args.no_progress)
    write_table(rows, args.table)
    failed = [r for r in rows if not r["ok"]]
    for r in failed:  # the error names the file where it came from the file's reader
        print(f"navhil batch: {r['error'] if r['file'] in r['error'] else r['file'] + ': ' + r['error']}",
              file=sys.stderr)
    print(f"navhil batch: {len(rows)} files, {len(rows) - len(failed)} done, {len(failed)} failed",
          file=sys.stderr)
    return EXIT_SOME_FAILED if failed else 0


def write_table(rows: Iterable[dict[str, Any]], path: str | Path | None) -> None:
    """The rows as CSV (columns: the union, in order of appearance) on stdout or to ``path``
    (``.json``: a list of objects)."""
    rows = list(rows)
    if path is not None and str(path).endswith(".json"):  # JSON has no NaN: a missing figure is null
        rows = [{k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in r.items()}
                for r in rows]
        Path(path).write_text(json.dumps(rows, indent=1, allow_nan=False))
        return
    columns: dict[str, None] = {}
    for r in rows:
        columns.update(dict.fromkeys(r))
    if path is None:
        _csv(rows, list(columns), sys.stdout)
        return
    with open(path, "w", newline="") as f:
        _csv(rows, list(columns), f)


def _csv(rows: list[dict[str, Any]], columns: list[str], out: Any) -> None:
    w = csv.DictWriter(out, fieldnames=columns, restval="", lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
