"""``navhil convert INPUT... -o out.mcap [--device NAME=FILE ...]``: raw dumps of the devices, dumps with
times (captures' raw channels, ``timestamp,hex`` text) and CAN logs (candump ``.log``, ``.asc``, ``.blf``)
into one capture (``tools.capture.convert``). Exit 1 when an input was cut short (converted up to where
it ends)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterable
from typing import Any

from drivers import registry
from tools.capture.convert import convert, rated_devices
from tools.capture.dumps import InputError

EXIT_INCOMPLETE = 1  # written, but from an input that was cut short


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("convert", help="device dumps, text dumps, CAN logs and captures into one capture")
    p.add_argument("inputs", nargs="*", metavar="INPUT", help="files to convert (device guessed for dumps)")
    p.add_argument("-o", "--output", required=True, help="the capture (.mcap) to write")
    p.add_argument("--device", action="append", default=[], metavar="NAME=FILE",
                   help=f"FILE is a dump of NAME ({', '.join(registry.DEVICES)}); may repeat")
    p.add_argument("--baud", action="append", default=[], metavar="NAME=BAUD",
                   help="line rate of NAME's dump (default: the rig's)")
    p.add_argument("--rate", action="append", default=[], metavar="NAME=HZ", help=_rate_help())
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def _rate_help() -> str:
    """--rate's help: per device the registry times by a rate, what the rate counts and its default."""
    parts = []
    for name, t in rated_devices().items():
        whose = f"{t.what}'s" if isinstance(t, registry.ByCounter) else f"{t.what}s'"
        parts.append(f"{name}: its {whose} rate (default {t.rate_hz:g}, the rig's)")
    return "; ".join(parts)


def run(args: argparse.Namespace) -> int:
    named = split_device_args(args.device, "--device")
    bauds = {name: _number(name, b, int) for name, b in split_device_args(args.baud, "--baud")}
    rates = {name: _number(name, r, float) for name, r in split_device_args(args.rate, "--rate")}
    result = convert(list(args.inputs), args.output, named, bauds, rates, progress=not args.no_progress)
    print(f"wrote {result['output']}: " + "; ".join(
        f"{s['file']} ({', '.join(x for x in (s['format'], s['device'], s['chosen']) if x)}) "
        f"{s['frames']} frames" for s in result["inputs"]), file=sys.stderr)
    for w in result["warnings"]:
        print(f"navhil convert: warning: {w}", file=sys.stderr)
    return EXIT_INCOMPLETE if result["warnings"] else 0


def _number(name: str, text: str, kind: type) -> Any:
    try:
        value = kind(text)
    except ValueError:
        value = 0
    if not value > 0 or not math.isfinite(value):
        raise InputError(f"{name}={text}: not a positive number")
    return value



def split_device_args(items: Iterable[str], option: str) -> list[tuple[str, str]]:
    """``NAME=VALUE`` options (``--device``, ``--baud``, ``--rate``) as (NAME, VALUE) pairs."""
    out = []
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise InputError(f"{option} wants NAME=VALUE, got {item!r}")
        out.append((name, value))
    return out
