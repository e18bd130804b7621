"""A day's files: when the logger starts a new part (``Split``), and the free-space guard that deletes the
oldest complete parts of its own output before the disk fills (``KeepFree``).

Part names and which files are a logger's own are ``tools.capture.drive``'s; the swap of writers at a
boundary is the recorder's (``tools.logger.recorder``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tools.capture import drive
from tools.errors import UserError

MB = 1_000_000  # --split-size counts bytes in SI megabytes ...
GB = 1_000_000_000  # ... and --keep-free in SI gigabytes


@dataclass(frozen=True)
class Split:
    """Start a new part once the current one holds ``size`` bytes or spans ``duration`` s, whichever
    comes first (None: no such limit)."""

    size: int | None = None
    duration: float | None = None

    @property
    def on(self) -> bool:
        return self.size is not None or self.duration is not None

    def due(self, started: float, now: float, size: int) -> bool:
        """Whether a part opened at ``started`` (s) that holds ``size`` bytes at ``now`` is full."""
        return ((self.duration is not None and now - started >= self.duration)
                or (self.size is not None and size >= self.size))

    def as_dict(self) -> dict[str, float | None]:
        return {"size_mb": None if self.size is None else self.size / MB, "duration_s": self.duration}


def free_bytes(folder: Path) -> int:
    """Bytes an unprivileged writer may still use on the file system of ``folder``."""
    st = os.statvfs(folder)
    return st.f_bavail * st.f_frsize


def disk_bytes(folder: Path) -> int:
    """The size of the file system of ``folder``."""
    st = os.statvfs(folder)
    return st.f_blocks * st.f_frsize


def check_keep_free(folder: Path, keep_free_gb: float) -> None:
    """A ``--keep-free`` (GB) the disk can never meet is refused before any port is opened."""
    try:
        size = disk_bytes(folder)
    except OSError as e:
        raise UserError(f"--keep-free: cannot read the size of the disk of {folder}: {e.strerror}") from None
    if keep_free_gb * GB >= size:  # in float: 1e308 GB is refused, not an overflow
        raise UserError(f"--keep-free {keep_free_gb:g} GB is not less than the whole disk of {folder} "
                        f"({size / GB:.3g} GB)")


class KeepFree:
    """Keeps ``keep_free`` bytes free on the disk of ``output`` by deleting the oldest complete parts of
    this output's runs (``drive.own_parts``: this run's and earlier ones', never another file and never
    the part being written, which is still a ``.part``). ``tell`` gets one line per deletion, and one
    when nothing is left to delete."""

    def __init__(self, output: Path, keep_free: int, tell: Callable[[str], None]) -> None:
        self.output = output
        self.folder = output.parent
        self.keep_free = keep_free
        self.tell = tell
        self.deleted: list[str] = []
        self._told_empty = False

    def check(self) -> list[Path]:
        """Delete oldest parts until the disk has ``keep_free`` bytes free (or none is left); returns
        what was deleted."""
        gone: list[Path] = []
        try:
            free = free_bytes(self.folder)
        except OSError:
            return gone
        if free >= self.keep_free:
            self._told_empty = False
            return gone
        for p in drive.own_parts(self.output):
            if free >= self.keep_free:
                break
            try:
                size = p.stat().st_size
                p.unlink()
            except OSError:
                continue  # gone meanwhile, or not ours to delete: the next one
            gone.append(p)
            self.deleted.append(p.name)
            free = free_bytes(self.folder)
            self.tell(f"keep-free: deleted {p.name} ({size / MB:.1f} MB), the oldest part of "
                      f"{drive.stem(self.output)}: {free / GB:.2f} GB free of the {self.keep_free / GB:g} "
                      "GB to keep")
        if free < self.keep_free and not self._told_empty:
            self._told_empty = True
            self.tell(f"keep-free: {free / GB:.2f} GB free, below {self.keep_free / GB:g} GB, and no "
                      f"complete part of {drive.stem(self.output)} is left to delete: recording goes on "
                      "until the disk is full")
        return gone
