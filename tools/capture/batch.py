"""The same per-file work over many files on Dask (``navhil batch``), one row a file.

Without a scheduler a local cluster of worker processes on 127.0.0.1 runs it (no dashboard); with
``tcp://HOST:PORT`` a running cluster does, and its workers must see the files at the same paths. A file
whose work fails is a row with its error; the others go on. ``convert`` writes ``OUT/NAME.mcap`` per
input (device guessed from the content, as ``navhil convert`` does) and summarises what it wrote, ``info``
summarises each capture, ``evaluate`` runs ``tools.capture.evaluation.evaluate_capture`` on each capture.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from tools.errors import UserError

RUNS = ("convert", "info", "evaluate")
CONNECT_TIMEOUT = 5.0  # s to reach a scheduler before saying it does not answer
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
    from tools.capture.convert import convert
    from tools.capture.reader import Capture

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
    from tools.capture.info import info

    r = info(path)
    decoders = r["decoders"].values()
    return {"complete": r["complete"], "duration_s": round(r["duration"], 6), "messages": r["messages"],
            "channels": len(r["channels"]), "gaps": sum(c["gaps"] or 0 for c in r["channels"]),
            "decoded_frames": sum(d["frames"] for d in decoders),
            "checksum_errors": sum(d["checksum_errors"] for d in decoders)}


def _evaluate(path: Path, options: dict[str, Any]) -> dict[str, Any]:
    from tools.capture.evaluation import evaluate_capture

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
