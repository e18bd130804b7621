"""``navhil batch DIR --run {convert,info,evaluate} [--scheduler ADDRESS]``: the same per-file work over
many files on Dask, gathered into one table (one row a file).

Without ``--scheduler`` a local cluster of worker processes on 127.0.0.1 runs it (no dashboard); with
``tcp://HOST:PORT`` a running cluster does, and its workers must see the files at the same paths. A file
whose work fails is a row with its error; the others go on. ``convert`` writes ``OUT/NAME.mcap`` per
input (device guessed from the content, as ``navhil convert`` does) and summarises what it wrote, ``info``
summarises each capture, ``evaluate`` runs ``tools.evaluate_cmd.evaluate_capture`` on each capture.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from tools.arguments import number_arg
from tools.atomic import check_output
from tools.errors import UserError

RUNS = ("convert", "info", "evaluate")
CONNECT_TIMEOUT = 5.0  # s to reach a scheduler before saying it does not answer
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
        from tools.evaluate_cmd import parse_methods, parse_starts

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


SCHEMES = ("tcp", "tls", "ws", "wss")  # the Dask transports that reach a scheduler on another host


def check_scheduler(address: str | None) -> None:
    """Refuse a scheduler address that is not SCHEME://HOST:PORT before a client is made: a client that
    fails on its address leaves a half-made object whose clean-up prints a traceback at exit."""
    if address is None:
        return
    from distributed.comm import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address, strict=True)
        _, port = parse_host_port(location)
    except (ValueError, TypeError):
        scheme, port = None, 0
    if scheme not in SCHEMES or not 0 < port < 65536:
        raise UserError(f"not a scheduler address: {address} (want tcp://HOST:PORT)")


def inputs(directory: str | Path, pattern: str) -> list[Path]:
    """The regular, visible files of ``directory`` matching ``pattern``, sorted (absolute paths)."""
    d = Path(directory)
    if not d.is_dir():
        raise UserError(f"{d} is not a directory")
    files = sorted(p.resolve() for p in d.glob(pattern)
                   if p.is_file() and not p.name.startswith(".") and not p.name.endswith(".part"))
    if not files:
        raise UserError(f"{d} has no files matching {pattern}")
    return files


# -- the per-file work (runs on the workers: module-level functions, plain values in and out) ----------
def _convert(path: Path, options: dict[str, Any]) -> dict[str, Any]:
    """Convert one input; the row says what was written from the conversion's own account (the
    decoders' counts), without reading the capture again (``--run info`` does that)."""
    from tools.capture import Capture
    from tools.convert_cmd import convert

    out_dir = Path(options["out_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / f"{path.stem}.mcap"
    result = convert([path], out)
    done = result["inputs"][0]
    with Capture(out) as c:
        messages = sum(n for _, n in c.topics().values())
    return {"output": str(out), "format": done["format"], "device": done["device"], "frames": done["frames"],
            "checksum_errors": done["stats"].get("checksum_errors", 0), "messages": messages,
            "warnings": "; ".join(result["warnings"])}


def _info(path: Path, options: dict[str, Any]) -> dict[str, Any]:
    return _summary(path)


def _summary(path: Path) -> dict[str, Any]:
    from tools.info_cmd import info

    r = info(path)
    decoders = r["decoders"].values()
    return {"complete": r["complete"], "duration_s": round(r["duration"], 6), "messages": r["messages"],
            "channels": len(r["channels"]), "gaps": sum(c["gaps"] or 0 for c in r["channels"]),
            "decoded_frames": sum(d["frames"] for d in decoders),
            "checksum_errors": sum(d["checksum_errors"] for d in decoders)}


def _evaluate(path: Path, options: dict[str, Any]) -> dict[str, Any]:
    from tools.evaluate_cmd import evaluate_capture

    result = evaluate_capture(str(path), options["methods"], length=options["outage_length"],
                              starts=options.get("starts") or "auto", count=options["outages"])
    # one row: the mean Max/RMS per method and the scalars; the per-outage rows stay in navhil evaluate
    return {"outages": len(result.get("outages", [])),
            **_flat({k: v for k, v in result.items() if k not in ("outages", "capture", "truth")})}


def _flat(value: Any, prefix: str = "") -> dict[str, Any]:
    """Nested results as one row: keys dotted, scalars kept, other values as JSON text."""
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    if isinstance(value, str | int | float | bool) or value is None:
        return {prefix.rstrip("."): value}
    try:
        return {prefix.rstrip("."): float(value)}  # numpy scalars
    except (TypeError, ValueError):
        return {prefix.rstrip("."): json.dumps(value, default=str)}


WORK = {"convert": _convert, "info": _info, "evaluate": _evaluate}


def run_one(work: str, path: str, options: dict[str, Any]) -> dict[str, Any]:
    """One file's work: a row {file, ok, error, seconds, ...}; a failure is a row, never an exception."""
    start = time.perf_counter()
    row: dict[str, Any] = {"file": str(path), "ok": True, "error": "", "worker_pid": os.getpid()}
    try:
        row.update(WORK[work](Path(path), options))
    except Exception as e:  # any failure of one file is that file's result; the batch goes on
        row.update(ok=False, error=str(e) if isinstance(e, UserError) else f"{type(e).__name__}: {e}")
    row["seconds"] = round(time.perf_counter() - start, 3)
    return row


# -- the cluster -----------------------------------------------------------------------------------------
def client(scheduler: str | None, workers: int, timeout: float) -> tuple[Any, Any]:
    """(Dask client, local cluster or None): the scheduler at ``scheduler`` within ``timeout`` s, or a
    local cluster of ``workers`` processes on loopback without a dashboard."""
    from distributed import Client, LocalCluster

    check_scheduler(scheduler)
    if scheduler:
        try:
            return Client(scheduler, timeout=f"{timeout}s", set_as_default=False), None
        except (OSError, TimeoutError) as e:
            raise UserError(f"the Dask scheduler at {scheduler} does not answer within {timeout:g} s "
                            f"({type(e).__name__})") from None
        except ValueError as e:
            raise UserError(f"not a scheduler address: {scheduler} ({e})") from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None)
    return Client(cluster, set_as_default=False), cluster


def batch(files: Sequence[str | Path], work: str, options: dict[str, Any] | None = None,
          scheduler: str | None = None, workers: int = 2, timeout: float = CONNECT_TIMEOUT,
          progress: bool = False) -> list[dict[str, Any]]:
    """``work`` on every file on Dask; the rows in the order of ``files``."""
    from distributed import as_completed

    if work not in WORK:
        raise UserError(f"unknown batch work {work!r} (known: {', '.join(RUNS)})")
    options = dict(options or {})
    if work == "convert":
        Path(options["out_dir"]).mkdir(parents=True, exist_ok=True)
    c, cluster = client(scheduler, workers, timeout)
    try:
        futures = {c.submit(run_one, work, str(f), options, pure=False): str(f) for f in files}
        rows = {}
        with tqdm(total=len(futures), desc=f"batch {work}", unit="file", file=sys.stderr,
                  disable=not progress or None) as bar:
            for fut in as_completed(list(futures), loop=c.loop):
                try:
                    rows[futures[fut]] = fut.result()
                except Exception as e:  # the worker itself died (killed, out of memory): still one row
                    rows[futures[fut]] = {"file": futures[fut], "ok": False,
                                          "error": f"worker lost: {type(e).__name__}: {e}"}
                bar.update(1)
    finally:
        c.close()
        if cluster is not None:
            cluster.close()
    return [rows[str(f)] for f in files]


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
