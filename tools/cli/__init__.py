"""``navhil``: one command line for the rig. Each subcommand lives in its own module under
tools/cli/commands/.

SIGTERM and SIGHUP (a closed SSH session) mean what Ctrl-C means, for every command: they raise
KeyboardInterrupt, so a command's clean-up runs (a half-written output is removed, children stopped) and
it exits 130. The commands that run until stopped (log, simulate --live, demo) take all three signals as
the request to stop.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import keyword
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from typing import NoReturn

from drivers.errors import DriverError
from tools import errors
from tools.errors import UserError

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
INTERRUPTS = (signal.SIGTERM, signal.SIGHUP)  # besides SIGINT, whose handler Python sets itself

# Subcommand NAME lives in tools/cli/commands/NAME.py (dashes as underscores, a Python keyword with an
# underscore after it: import_.py) with add_parser(sub) and its run.
COMMANDS = ("decode", "demo", "log", "recover", "convert", "info", "export", "plot", "batch", "evaluate",
            "simulate", "import", "hil-test", "replay")


class OneLineParser(argparse.ArgumentParser):
    """A mistake in the arguments is one line, ``navhil CMD: what is wrong (see navhil CMD --help)``,
    and exit 2, as every other user error is; the usage stays in ``--help``."""

    def error(self, message: str) -> NoReturn:
        _say(f"{self.prog}: {message} (see {self.prog} --help)")
        raise SystemExit(EXIT_USAGE)


def module_name(command: str) -> str:
    """The module of tools/cli/commands/ that holds ``command``."""
    name = command.replace("-", "_")
    return f"{name}_" if keyword.iskeyword(name) else name


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The parser. Only the command named in ``argv`` is imported (commands pull in numba, scipy, dask:
    seconds of start-up that a logger or a decode must not pay); without one, all are, for the help."""
    chosen = next((a for a in argv if not a.startswith("-")), None)
    p = OneLineParser(prog="navhil", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser)
    for name in COMMANDS:
        if chosen in COMMANDS and name != chosen:
            sub.add_parser(name)
        else:
            importlib.import_module(f"tools.cli.commands.{module_name(name)}").add_parser(sub)
    return p


@contextlib.contextmanager
def interrupt_on_stop_signals() -> Iterator[None]:
    """While inside: SIGTERM and SIGHUP raise KeyboardInterrupt, as SIGINT does, unless they are ignored
    (``nohup``) or handled already; the handlers before are put back on the way out (``main`` also runs
    in-process, in tests). Signal handlers belong to the main thread: elsewhere this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, *INTERRUPTS)}
    for sig in INTERRUPTS:  # SIGINT keeps Python's own handler, which the replay's children rely on
        if before[sig] == signal.SIG_DFL:
            signal.signal(sig, errors.interrupt)
    errors.clear_stop()
    try:
        yield
    finally:
        for sig, handler in before.items():
            if handler is not None:
                signal.signal(sig, handler)
        errors.clear_stop()


def _say(text: str) -> None:
    try:
        print(text, file=sys.stderr)
    except OSError:  # stderr went with the terminal (SIGHUP)
        pass


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # a usage error (one line, 2) or --help (0): an exit code, also in-process
        return e.code if isinstance(e.code, int) else EXIT_USAGE
    with interrupt_on_stop_signals():
        try:
            return int(args.run(args) or 0)
        except (UserError, DriverError) as e:
            _say(f"navhil {args.command}: {e}")
            return EXIT_USAGE
        except KeyboardInterrupt:
            _say(f"navhil {args.command}: interrupted")
            return EXIT_INTERRUPTED
        except BrokenPipeError:
            return 0
