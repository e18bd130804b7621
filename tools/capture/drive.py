"""A drive recorded in parts: how the logger names them, and which files a reader takes as one drive.

The logger's ``--split-size`` / ``--split-duration`` write ``NAME-YYYYmmddTHHMMSS-NNN.mcap`` next to the
output ``NAME.mcap``: the UTC time the part was opened, then its index in the run from 000, so the names
sort in time. Each part is a complete capture of its own; its ``navhil`` record says which run it
belongs to and where it lies in it (``part``: docs/capture-format.md#parts).

``parts(path)`` turns what a user gives (a file, a folder, a glob) into the files of one drive, in order;
``tools.capture.reader.Capture`` reads those as one capture. ``own_parts`` lists the complete parts a
logger with output ``NAME`` may delete to keep its disk from filling (``--keep-free``): files whose name
matches its pattern exactly, nothing else.
"""

from __future__ import annotations

import glob
import re
from datetime import UTC, datetime
from pathlib import Path

from tools.capture import CaptureError

SUFFIX = ".mcap"
STAMP = "%Y%m%dT%H%M%S"
GLOB_CHARS = set("*?[")


def stem(output: Path) -> str:
    """NAME of an output ``NAME.mcap`` (the whole name when it has another suffix)."""
    return output.name[:-len(SUFFIX)] if output.name.endswith(SUFFIX) else output.name


def part_name(output: Path, posix_s: float, index: int) -> Path:
    """The path of part ``index`` of output ``NAME.mcap``, opened at ``posix_s`` (UTC)."""
    when = datetime.fromtimestamp(posix_s, UTC).strftime(STAMP)
    return output.with_name(f"{stem(output)}-{when}-{index:03d}{SUFFIX}")


def part_pattern(output: Path) -> re.Pattern[str]:
    """The names of the parts any run with output ``NAME.mcap`` writes."""
    return re.compile(re.escape(stem(output)) + r"-\d{8}T\d{6}-\d{3,}" + re.escape(SUFFIX))


def own_parts(output: Path) -> list[Path]:
    """The complete parts of this output's runs in its folder, oldest first (by name, which sorts in
    time): regular files only, never a ``.part`` being written, never a file of another name."""
    pattern = part_pattern(output)
    folder = output.parent
    try:
        names = [e for e in folder.iterdir() if pattern.fullmatch(e.name)]
    except OSError:
        return []
    return sorted((p for p in names if p.is_file() and not p.is_symlink()), key=lambda p: p.name)


def is_drive(path: str | Path) -> bool:
    """Whether ``path`` names more than one file's worth: a folder or a glob."""
    text = str(path)
    return Path(text).is_dir() or (not Path(text).exists() and bool(GLOB_CHARS & set(text)))


def parts(path: str | Path) -> list[Path]:
    """The files ``path`` stands for, in name order: itself when it is a file (or names nothing: the
    reader then says it cannot read it); the ``.mcap`` files of a folder; the matches of a glob."""
    text = str(path)
    p = Path(text)
    if p.is_dir():
        found = sorted((q for q in p.iterdir() if q.name.endswith(SUFFIX) and not q.name.startswith(".")
                        and q.is_file()), key=lambda q: q.name)
        if not found:
            raise CaptureError(f"{p} holds no {SUFFIX} file")
        return found
    if p.exists() or not GLOB_CHARS & set(text):
        return [p]
    found = sorted((Path(q) for q in glob.glob(text) if Path(q).is_file()), key=lambda q: q.name)
    if not found:
        raise CaptureError(f"{text} matches no file")
    return found
