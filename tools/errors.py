"""Errors a user can cause, and the checks that find them. The CLI turns them into one line on stderr
and exit code 2."""

from __future__ import annotations

import math


class UserError(Exception):
    """A mistake in what the user asked for (bad name, missing file, unreadable port ...)."""


def in_range(value: float, above: float | None = 0.0) -> bool:
    """Whether ``value`` is finite and (unless ``above`` is None) greater than ``above``: the one check of
    a user's number, on the command line (``tools.cli.arguments.number_arg``) and in a rig's TOML file
    (``tools.logger.config``)."""
    return math.isfinite(value) and (above is None or value > above)
