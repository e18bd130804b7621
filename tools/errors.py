"""Errors a user can cause, and the checks that find them. The CLI turns them into one line on stderr
and exit code 2."""

from __future__ import annotations

import math
from types import FrameType
from typing import NoReturn


class UserError(Exception):
    """A mistake in what the user asked for (bad name, missing file, unreadable port ...)."""


def in_range(value: float, above: float | None = 0.0) -> bool:
    """Whether ``value`` is finite and (unless ``above`` is None) greater than ``above``: the one check of
    a user's number, on the command line (``tools.cli.arguments.number_arg``) and in a rig's TOML file
    (``tools.logger.config``)."""
    return math.isfinite(value) and (above is None or value > above)


_stop_signal: int | None = None  # the stop signal that came, while the command line's handlers are in


def interrupt(signum: int, frame: FrameType | None) -> NoReturn:
    """The handler of a stop signal (SIGINT, SIGTERM, SIGHUP) while a command runs: KeyboardInterrupt, and
    the signal remembered. A KeyboardInterrupt raised where Python swallows it (inside a ``__del__``, as
    numba's compiler has them) would let the work finish as if nothing came; ``check_stop`` raises it
    again before a result is given its final name."""
    global _stop_signal
    _stop_signal = signum
    raise KeyboardInterrupt


def check_stop() -> None:
    """KeyboardInterrupt if a stop signal came (``interrupt``), even one whose exception was swallowed."""
    if _stop_signal is not None:
        raise KeyboardInterrupt


def clear_stop() -> None:
    global _stop_signal
    _stop_signal = None
