"""``navhil log --keep-free GB``: before the disk's free space falls below GB, the logger deletes the
oldest complete parts of its own output (this run's and earlier runs' NAME-YYYYmmddTHHMMSS-NNN.mcap), and
never any other file nor the part it is writing. Run on a small tmpfs, as a real logger process."""

from __future__ import annotations

import os
import subprocess

import pytest

from tests.logger_parts import record
from tests.test_logger import ports  # noqa: F401  (a fixture)
from tools.capture.reader import Capture

MiB = 1 << 20
OLD_RUN = "drive-20260101T000000"


@pytest.fixture
def disk(tmp_path):
    """An 8 MiB tmpfs."""
    d = tmp_path / "disk"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(d)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], check=False)


def _fill(path, n: int) -> bytes:
    data = os.urandom(n)
    path.write_bytes(data)
    return data


def _free(folder) -> int:
    st = os.statvfs(folder)
    return st.f_bavail * st.f_frsize


def _others(disk) -> dict:
    """Files no logger of output drive.mcap may ever delete: other names, a .part, a folder's file."""
    names = ["drive-notes.mcap", "other-20260101T000000-000.mcap", f"{OLD_RUN}-002.mcap.part", "notes.txt",
             "drive-20260101T000000-7.mcap", "xdrive-20260101T000000-000.mcap"]
    out = {n: _fill(disk / n, 64 * 1024) for n in names}
    (disk / "sub").mkdir()
    out["sub/drive-20260101T000000-000.mcap"] = _fill(disk / "sub" / "drive-20260101T000000-000.mcap", 1024)
    return out


def _run(ports, disk, seconds: float, keep_free_gb: float, *extra: str) -> str:  # noqa: F811
    return record(ports, disk / "drive.mcap", seconds, "--keep-free", repr(keep_free_gb), *extra)[1]


def test_the_oldest_earlier_part_goes_first_and_only_as_much_as_needed(ports, disk):  # noqa: F811
    others = _others(disk)
    oldest, older = disk / f"{OLD_RUN}-000.mcap", disk / f"{OLD_RUN}-001.mcap"
    _fill(oldest, int(1.5 * MiB))
    kept = _fill(older, int(1.5 * MiB))
    # one old part's room more than is free now (less the little this run writes)
    keep = _free(disk) + 1.5 * MiB - 0.5 * MiB
    err = _run(ports, disk, 3.0, keep / 1e9)
    assert not oldest.exists() and older.read_bytes() == kept
    for name, data in others.items():
        assert (disk / name).read_bytes() == data, name
    assert f"keep-free: deleted {oldest.name}" in err and older.name not in err
    (out,) = [p for p in disk.iterdir() if p.name.startswith("drive.mcap")]
    with Capture(out) as c:
        assert c.complete
        assert c.records("log")[0]["keep_free"]["deleted"] == [oldest.name]
        assert any("keep-free: deleted" in m.message for _, m in c.decoded("/diagnostics"))


def test_this_runs_own_parts_go_too_but_never_the_one_being_written(ports, disk):  # noqa: F811
    others = _others(disk)
    others["filler"] = _fill(disk / "filler", 4 * MiB)
    for k in range(2):
        _fill(disk / f"{OLD_RUN}-{k:03d}.mcap", MiB)
    keep = _free(disk) + 3 * MiB  # more than every deletable part frees: everything of ours goes
    err = _run(ports, disk, 6.0, keep / 1e9, "--split-duration", "1.5")
    for name, data in others.items():
        assert (disk / name).read_bytes() == data, name
    ours = sorted(p.name for p in disk.iterdir() if p.name not in others and p.is_file())
    # the earlier run's parts are gone, and every part of this run but the last, written at the end
    assert len(ours) == 1, ours
    assert not ours[0].startswith(OLD_RUN)
    assert err.count("keep-free: deleted") >= 4
    assert "no complete part of drive is left to delete" in err
    with Capture(disk / ours[0]) as c:
        assert c.complete and c.metadata["part"]["index"] >= 2
        deleted = c.records("log")[0]["keep_free"]["deleted"]
    assert deleted[:2] == [f"{OLD_RUN}-000.mcap", f"{OLD_RUN}-001.mcap"]  # oldest first
    assert all(n.startswith("drive-") and n.endswith(".mcap") for n in deleted)
