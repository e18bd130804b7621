"""Fixtures more than one test module uses."""

from __future__ import annotations

import os
import signal
import subprocess

import pytest
from hypothesis import settings

# In CI (CI=true) every property test draws the same examples on every run, so a landing never depends
# on the draw; on a developer's machine they keep exploring new ones, which is where they find bugs.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI") == "true":
    settings.load_profile("ci")

# The tests stop loggers, replays and benches with SIGINT and SIGHUP and expect what a terminal gives
# them. A suite started in the background of a script (SIGINT ignored) or under nohup (SIGHUP ignored)
# hands those dispositions on to every child, which then rightly keeps running: give the children the
# terminal's.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
if signal.getsignal(signal.SIGHUP) == signal.SIG_IGN:
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs, nearly full."""
    disk = tmp_path / "disk"
    disk.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        filler = disk / "filler"
        with open(filler, "wb") as f:
            try:
                while True:
                    f.write(b"\0" * 65536)
                    f.flush()
            except OSError:
                pass
        os.truncate(filler, max(0, filler.stat().st_size - 48 * 1024))  # room for a few seconds
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)
