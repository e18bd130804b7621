"""Checked argparse types: every number an option takes is refused when parsed if it is not finite or
not in its range, so a bad value is one line before any work (``tools.cli``'s parser)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def in_range(value: float, above: float | None = 0.0) -> bool:
    """Whether ``value`` is finite and (unless ``above`` is None) greater than ``above``."""
    return math.isfinite(value) and (above is None or value > above)


def number_arg(kind: type[int] | type[float] = float, above: float = 0.0) -> Callable[[str], float]:
    """An argparse ``type``: the option's text as a finite ``kind`` greater than ``above``. NaN, inf,
    0 or a negative value are refused by argparse, before the command does any work."""
    what = (f"{'a whole number' if kind is int else 'a number'} "
            + ("of 0 or more" if kind is int and above == -1 else f"greater than {above:g}"))

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {what}, not {text!r}") from None
        if not in_range(value, above):
            raise argparse.ArgumentTypeError(f"must be {what}, not {text!r}")
        return value

    parse.__name__ = kind.__name__  # what the option takes, as for a plain type=int or type=float
    return parse


SEED = number_arg(int, above=-1)  # a random generator's seed: 0, 1, 2, ...
