"""``navhil recover PART -o OUT``: a capture whose writer was stopped (SIGKILL, power loss, full disk)
rewritten as a complete MCAP with everything that reached the disk."""

from __future__ import annotations

import argparse
import sys

from tools.capture import recover


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("recover", help="complete an interrupted capture (.mcap.part) into a readable MCAP")
    p.add_argument("input", help="the interrupted capture (usually NAME.mcap.part)")
    p.add_argument("-o", "--output", required=True, help="the complete MCAP to write")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    kept = recover(args.input, args.output)
    total = sum(kept.values())
    detail = ", ".join(f"{topic} {n}" for topic, n in sorted(kept.items()))
    print(f"recovered {total} messages into {args.output}: {detail}", file=sys.stderr)
    return 0
