"""``timestamp,hex`` text dumps: one read a line, its time in seconds (POSIX or relative), a comma, then
its bytes in hex; ``#`` comments, blank lines and a ``timestamp,hex`` header are skipped."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

from tools.capture.dumps import InputError

TIMED_LINE = re.compile(rb"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*,\s*([0-9A-Fa-f]*)\s*$")
HEADER = re.compile(rb"^\s*(#.*|timestamp\s*,\s*hex\s*|)$", re.IGNORECASE)


def looks_timed(data: bytes, cut: bool) -> bool:
    """Whether the first bytes of a file are a ``timestamp,hex`` dump; ``cut``: they end where the
    reading stopped, maybe in the middle of a line."""
    lines = [ln for ln in data.splitlines()[:50] if not HEADER.match(ln)]
    if cut:
        lines = lines[:-1]  # may be cut in the middle
    return bool(lines) and all(TIMED_LINE.match(ln) for ln in lines)


def sample(data: bytes) -> bytes:
    """The bytes of the first lines of a dump's start, joined: what a device guess reads."""
    return b"".join(bytes.fromhex(m.group(2).decode()) for ln in data.splitlines()[:2000]
                    if (m := TIMED_LINE.match(ln)) and not len(m.group(2)) % 2)  # not a line cut short


def read_timed(path: Path) -> Iterator[tuple[float, bytes]]:
    """(t, bytes) of each line of a ``timestamp,hex`` dump; a line that is neither is one clear error."""
    try:
        with open(path, "rb") as f:
            for n, line in enumerate(f, 1):
                m = TIMED_LINE.match(line)
                if m is None:
                    if HEADER.match(line):
                        continue
                    raise InputError(f"{path}:{n}: not a 'timestamp,hex' line")
                if len(m.group(2)) % 2:
                    raise InputError(f"{path}:{n}: odd number of hex digits")
                yield float(m.group(1)), bytes.fromhex(m.group(2).decode())
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror}") from None
