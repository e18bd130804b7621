"""``navhil``: one command line for the rig. Each subcommand lives in its own module under tools/."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from drivers.errors import DriverError
from tools.errors import UserError

EXIT_USAGE = 2

# Subcommand NAME lives in tools/NAME_cmd.py (dashes as underscores) with add_parser(sub) and its run.
COMMANDS = ("decode", "demo", "log", "recover", "convert", "info", "export", "plot", "batch", "evaluate",
            "simulate", "import", "hil-test")


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The parser. Only the command named in ``argv`` is imported (commands pull in numba, scipy, dask:
    seconds of start-up that a logger or a decode must not pay); without one, all are, for the help."""
    chosen = next((a for a in argv if not a.startswith("-")), None)
    p = argparse.ArgumentParser(prog="navhil", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        if chosen in COMMANDS and name != chosen:
            sub.add_parser(name)
        else:
            importlib.import_module(f"tools.{name.replace('-', '_')}_cmd").add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (UserError, DriverError) as e:
        print(f"navhil {args.command}: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"navhil {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
