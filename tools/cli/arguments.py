"""Checked option values. ``number_arg``: argparse types that refuse, when parsed, every number that is
not finite or not in its range, so a bad value is one line before any work (``tools.cli``'s parser);
``parse_methods`` and ``parse_starts``: the methods and outage starts ``evaluate`` and ``batch`` take."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from tools.errors import UserError, in_range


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


def parse_methods(text: str) -> list[str]:
    """The comma-separated fusion method names of ``text``; UserError naming the known ones when one is
    not known or none is given."""
    from fusion import methods  # numba and scipy: loaded only by the commands that fuse

    names = [m.strip() for m in text.split(",") if m.strip()]
    unknown = [m for m in names if not methods.known(m)]
    if unknown or not names:
        raise UserError(f"unknown method {', '.join(unknown) or '(none given)'}; "
                        f"known: {', '.join(methods.names())}")
    return names


def parse_starts(text: str, option: str = "--outages") -> list[float] | str:
    """``auto``, ``real`` or the comma-separated outage starts (s, finite, >= 0) of ``option``."""
    if text in ("auto", "real"):
        return text
    try:
        starts = [float(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise UserError(f"{option} takes auto, real or comma-separated seconds, not {text!r}") from None
    if not starts or any(not math.isfinite(s) or s < 0 for s in starts):
        raise UserError(f"{option} takes auto, real or comma-separated seconds >= 0, not {text!r}")
    return starts
