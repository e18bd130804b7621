"""Files that appear under their name only when complete, and never at the cost of another file.

A batch output (a conversion, a recovery, an export, a plot) is written to a temporary file of its own,
made next to the output with ``O_EXCL`` (``tempfile.mkstemp``), so it can never be an input, an older
file or a file another process is writing; it is renamed over the output at the end and removed when
writing fails or is interrupted. Before the rename the output is checked: not an input of the job, not
a file another navhil process holds its write lock on.

The logger's capture is the exception: it is written as ``NAME.part`` on purpose (``navhil recover``
completes it after a crash), created with ``O_EXCL`` and held under an exclusive ``flock`` while it is
written, so that no other command treats it as finished or replaces it.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from tools.errors import UserError, check_stop

PART_SUFFIX = ".part"


def part_path(path: Path) -> Path:
    """Where the logger writes ``path`` until it is complete."""
    return path.with_name(path.name + PART_SUFFIX)


def check_output(path: str | Path, inputs: Iterable[str | Path] = (), what: str = "output") -> Path:
    """Refuse, before any work is done, an output that cannot be written or would destroy something:
    a directory, a missing or unwritable folder (probed by making a file there: root passes every
    permission check, /proc refuses files), one of ``inputs``, or a file another process is writing."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"{what} {path} is a directory: give a file name")
    parent = path.parent
    if not parent.is_dir():
        raise UserError(f"cannot write {path}: {parent} is not a directory")
    refused = cannot_make_files(parent)
    if refused is not None:
        raise UserError(f"cannot write {path}: {refused}")
    for p in inputs:
        if same_file(path, p):
            raise UserError(f"{path} is also an input: write the {what} to another file")
    if is_locked(path):
        raise UserError(f"{path} is being written by another process: give another name")
    return path


def cannot_make_files(folder: Path) -> str | None:
    """Why no file can be made in ``folder`` (the system's reason), or None: probed by making one and
    removing it, since root passes every permission check and /proc refuses files."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".navhil.", suffix=".probe")
    except OSError as e:
        return e.strerror or type(e).__name__
    os.close(fd)
    os.unlink(probe)
    return None


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether ``a`` and ``b`` name one file (the same path, or links to one inode)."""
    a, b = Path(a), Path(b)
    try:
        return os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def is_locked(path: str | Path) -> bool:
    """Whether another process holds the write lock (``lock``) on ``path``."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)
    return False


def lock(fd: int, path: str | Path) -> None:
    """Take the exclusive write lock on an open file; UserError when another process has it."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        raise UserError(f"{path} is being written by another process") from None


def temporary(path: Path) -> Path:
    """A new empty file next to ``path``, made with ``O_EXCL``: no other file can be it."""
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as e:
        raise UserError(f"cannot write {path}: {e.strerror}") from None
    try:
        mask = os.umask(0)  # mkstemp makes 0600; the output gets what open() would have given it
        os.umask(mask)
        os.fchmod(fd, 0o666 & ~mask)
    finally:
        os.close(fd)
    return Path(tmp)


class RenameRefused(UserError):
    """The finished result was not renamed over its output: it stays under its temporary name."""


def commit(tmp: Path, path: Path, inputs: Iterable[str | Path] = ()) -> None:
    """Rename the finished ``tmp`` over ``path``, checking once more that ``path`` is neither an input
    nor a file another process is writing (either could have appeared while the job ran)."""
    if any(same_file(path, p) for p in inputs) or is_locked(path):
        raise RenameRefused(f"{path} became an input or a file another process writes while this ran: "
                        f"the result is kept as {tmp}")
    os.replace(tmp, path)


@contextmanager
def replacing(path: str | Path, inputs: Iterable[str | Path] = ()) -> Iterator[Path]:
    """Write to the yielded temporary path; on leaving, it replaces ``path``, or is removed if anything
    failed or the job was interrupted."""
    path = Path(path)
    inputs = list(inputs)
    tmp = temporary(path)
    try:
        yield tmp
        check_stop()  # a stop whose KeyboardInterrupt was swallowed still leaves no output
        commit(tmp, path, inputs)
    except RenameRefused:
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: str | Path, text: str) -> None:
    """Replace ``path`` with a file holding ``text``: written to a temporary of its own beside it and
    renamed over it, so a reader sees the old content or the new, never a part. Not fsynced: a file
    rewritten each second for a display is worth no disk flush; after a power loss it holds one of its
    versions or, at worst, is empty."""
    path = Path(path)
    tmp = temporary(path)
    try:
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
