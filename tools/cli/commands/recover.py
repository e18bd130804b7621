"""``navhil recover INPUT -o OUT``: a capture whose writer was stopped (SIGKILL, power loss, full disk), or
one with damaged chunks, rewritten as a complete MCAP with every message that verifies.

The input is only read, never written, truncated or removed: the output goes to a temporary file of
its own and is renamed at the end, and an output that is the input or a file another process is
writing is refused before anything is done. Exit 0 when messages were kept (what was lost is listed on
stderr and in ``--json``), 1 when nothing could be kept (no output is written), 2 for a user error.
"""

from __future__ import annotations

import argparse
import json
import sys

from tools.capture.atomic import is_locked
from tools.capture.reader import describe
from tools.capture.recover import NothingRecovered, recover

EXIT_NOTHING = 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("recover", help="complete an interrupted or damaged capture into a readable MCAP")
    p.add_argument("input", help="the interrupted capture (usually NAME.mcap.part) or a damaged one")
    p.add_argument("-o", "--output", required=True, help="the complete MCAP to write")
    p.add_argument("--json", action="store_true", help="what was kept and lost as one JSON object")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if is_locked(args.input):
        print(f"navhil recover: {args.input} is still being written by another process: recovering what "
              "is on disk now (it is left as it is)", file=sys.stderr)
    try:
        r = recover(args.input, args.output)
    except NothingRecovered as e:
        if args.json:
            print(json.dumps({"output": None, "kept": {}, "error": str(e)}))
        print(f"navhil recover: {e}", file=sys.stderr)
        return EXIT_NOTHING
    total = sum(r.kept.values())
    detail = ", ".join(f"{topic} {n}" for topic, n in sorted(r.kept.items()))
    print(f"recovered {total} messages into {args.output}: {detail}", file=sys.stderr)
    for d in r.lost:
        print(f"navhil recover: {describe(d)}", file=sys.stderr)
    if r.orphaned:
        print(f"navhil recover: {r.orphaned} messages skipped: their channel was in a damaged part",
              file=sys.stderr)
    if r.tail:
        print(f"navhil recover: the last {r.tail} bytes are a record cut short (the writer was stopped): "
              "what they held is lost", file=sys.stderr)
    if args.json:
        print(json.dumps({"output": args.output, "kept": r.kept, "lost": r.lost, "orphaned": r.orphaned,
                          "tail_bytes": r.tail, "input_complete": r.complete_input}, indent=1))
    return 0
