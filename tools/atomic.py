"""Files that appear under their name only when complete: written as ``NAME.part``, renamed at the end,
removed when writing fails. Every navhil output follows this; a capture's writer keeps its ``.part``
after a crash on purpose (``navhil recover`` completes it), so it manages its own."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

PART_SUFFIX = ".part"


def part_path(path: Path) -> Path:
    """Where ``path`` is written until it is complete."""
    return path.with_name(path.name + PART_SUFFIX)


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Write to the yielded part path; on leaving, it replaces ``path``, or is removed if anything failed."""
    part = part_path(Path(path))
    try:
        yield part
        os.replace(part, path)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
