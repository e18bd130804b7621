"""navhil batch on a real Dask cluster of worker processes on loopback: every file's row in one table, a
broken input reported with its error without stopping the rest, a scheduler that does not answer in one
line."""

from __future__ import annotations

import csv
import json
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.test_convert import make_dumps
from tools.capture.batch import batch, run_one
from tools.capture.reader import Capture
from tools.cli import main
from tools.cli.commands.batch import write_table

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """A LocalCluster as the issue asks: 127.0.0.1, processes, 2 workers, no dashboard."""
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address=None)
    try:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cluster.scheduler_address
    finally:
        cluster.close()


@pytest.fixture
def inputs(tmp_path: Path) -> Path:
    d = tmp_path / "dumps"
    make_dumps(d, 3)
    (d / "broken.bin").write_bytes(b"\x00\x01 not a device at all \xfe" * 100)  # nothing decodes it
    return d


def test_batch_convert_then_info_with_a_broken_input(inputs: Path, tmp_path: Path, scheduler: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "captures"
    table = tmp_path / "convert.csv"
    code = main(["batch", str(inputs), "--run", "convert", "-o", str(out), "--scheduler", scheduler,
                 "--table", str(table), "--no-progress"])
    assert code == 1  # one file failed
    err = capsys.readouterr().err
    assert "broken.bin: unknown format" in err and "4 files, 3 done, 1 failed" in err
    with table.open() as f:
        rows = {Path(r["file"]).name: r for r in csv.DictReader(f)}
    assert sorted(rows) == ["broken.bin", "gps.bin", "imu.bin", "kvh.bin"]
    assert rows["broken.bin"]["ok"] == "False" and "unknown format" in rows["broken.bin"]["error"]
    assert not (out / "broken.mcap").exists() and not list(out.glob("*.part"))
    assert {n: (rows[n]["device"], int(rows[n]["frames"])) for n in ("gps.bin", "imu.bin", "kvh.bin")} == {
        "gps.bin": ("superstar2", 3), "imu.bin": ("imu440", 300), "kvh.bin": ("kvh", 30)}
    with Capture(out / "imu.mcap") as c:
        assert b"".join(d for _, d in c.raw("imu440")) == (inputs / "imu.bin").read_bytes()
    summary = tmp_path / "info.json"
    assert main(["batch", str(out), "--run", "info", "--scheduler", scheduler, "--table", str(summary),
                 "--no-progress"]) == 0
    info_rows = json.loads(summary.read_text())
    assert [Path(r["file"]).name for r in info_rows] == ["gps.mcap", "imu.mcap", "kvh.mcap"]
    assert [r["decoded_frames"] for r in info_rows] == [3, 300, 30] and all(r["complete"] for r in info_rows)


@pytest.mark.filterwarnings("ignore:Port 8787 is already in use")  # the module's cluster has it
def test_batch_on_its_own_local_cluster(inputs: Path, tmp_path: Path) -> None:
    files = sorted(inputs.iterdir())
    rows = batch(files, "convert", {"out_dir": str(tmp_path / "o")}, workers=2)
    assert [r["ok"] for r in rows] == [False, True, True, True], rows  # broken.bin sorts first
    assert [Path(r["file"]).name for r in rows] == [f.name for f in files]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_scheduler_that_does_not_answer(inputs: Path, capsys: pytest.CaptureFixture[str]) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"
    assert main(["batch", str(inputs), "--run", "info", "--pattern", "*.bin", "--scheduler", address,
                 "--timeout", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"navhil batch: the Dask scheduler at {address} does not answer within 1 s (OSError)"


def test_one_file_failing_is_a_row_not_an_exception(tmp_path: Path) -> None:
    row = run_one("info", str(tmp_path / "missing.mcap"), {})
    assert row["ok"] is False and "cannot read" in row["error"] and row["seconds"] >= 0
    (tmp_path / "x.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 10)
    assert "x.mcap" in run_one("info", str(tmp_path / "x.mcap"), {})["error"]


@pytest.mark.slow  # the navigator's numba kernels compile on a cold cache
def test_batch_evaluate(tmp_path: Path, scheduler: str) -> None:
    from firmware_sim.streams import drive
    from tools.capture.simulated import write_capture

    d = tmp_path / "captures"
    d.mkdir()
    write_capture(drive("suburban", seed=3, duration=90.0), d / "drive.mcap")
    (d / "no-truth.mcap").write_bytes((d / "drive.mcap").read_bytes()[:4000])  # cut: no truth in it
    rows = batch(sorted(d.iterdir()), "evaluate", {"methods": ["kf"], "outage_length": 15.0, "outages": 1,
                                                    "starts": [50.0]}, scheduler=scheduler)
    good, cut = rows
    assert good["ok"], good["error"]
    assert good["outages"] == 1 and 0 < good["mean.kf.rms"] <= good["mean.kf.max"] < 200
    assert not cut["ok"] and "no-truth.mcap" in cut["error"]


def test_a_json_table_has_null_where_a_figure_is_missing(tmp_path: Path) -> None:
    path = tmp_path / "t.json"
    write_table([{"file": "a.mcap", "ok": True, "mean.kf.rms": float("nan"), "mean.kf.max": 2.5}], path)
    [row] = json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    assert row == {"file": "a.mcap", "ok": True, "mean.kf.rms": None, "mean.kf.max": 2.5}
