"""CAN logs, read by python-can (``can.LogReader``): candump ``-l`` ``.log`` files, Vector ``.asc`` and
``.blf``. A message's ``timestamp`` is in seconds, POSIX or relative, as the log has it."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import can

from tools.capture.dumps import InputError

CAN_SUFFIXES = (".log", ".asc", ".blf")
_CANDUMP_LINE = re.compile(rb"\s*\(\d+(\.\d*)?\)\s+\S+\s+[0-9A-Fa-f]+#")  # candump -l: (ts) can0 ID#DATA


def is_can_log(path: Path, data: bytes) -> bool:
    """Whether ``path`` (whose first bytes are ``data``) is a CAN log: an ``.asc`` or ``.blf`` file, or a
    ``.log`` that starts as candump writes one (other ``.log`` files are text of any kind)."""
    suffix = path.suffix.lower()
    return suffix in (".asc", ".blf") or (suffix == ".log" and _CANDUMP_LINE.match(data) is not None)


def read_can(path: Path) -> Iterator[can.Message]:
    """The messages of a CAN log, as python-can reads it (its ``timestamp`` in s, POSIX or relative)."""
    try:
        reader = can.LogReader(str(path))
    except Exception as e:  # python-can raises what its reader raises: say which file, in one line
        raise InputError(f"{path}: python-can cannot read it as a CAN log ({e})") from None
    n = 0
    try:
        for msg in reader:
            n += 1
            yield msg
    except Exception as e:  # a log cut short or damaged: python-can's own error, with where it broke
        raise InputError(f"{path}: CAN log unreadable after {n} messages ({e})") from None
    finally:
        reader.stop()
