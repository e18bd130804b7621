"""Bad arguments, given the way a user gives them (``python -m tools.cli`` in a subprocess): each is refused
with exit 2 and one line ``navhil CMD: ...`` on stderr (argparse's usage lines aside, for the options it
checks), no traceback, before any work is done (nothing on stdout, no output file)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RTK = ROOT / "tests" / "data" / "rtklibexplorer-drive0708"


def navhil(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def refused(r: subprocess.CompletedProcess[str], command: str, *words: str) -> str:
    """Assert exit 2 and one line of ours (``navhil CMD: ...``) holding ``words``; any other line is
    argparse's usage, and only for an error argparse reports. Returns the line."""
    lines = r.stderr.splitlines()
    ours = [line for line in lines if line.startswith(f"navhil {command}: ")]
    assert r.returncode == 2, r.stderr
    assert len(ours) == 1, r.stderr
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr
    others = [line for line in lines if line not in ours]
    if "error: argument" in ours[0]:
        assert all(line.startswith(("usage: ", " ")) for line in others), r.stderr
    else:
        assert others == [], r.stderr
    for w in words:
        assert w in ours[0], ours[0]
    return ours[0]


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """90 s of suburban: the simulated receiver's first fix (and so the alignment) comes at 45 s."""
    path = tmp_path_factory.mktemp("bad_args") / "drive.mcap"
    r = navhil("simulate", "suburban", "--duration", "90", "-o", str(path), "--no-progress")
    assert r.returncode == 0, r.stderr
    return path


# -- navhil evaluate ----------------------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "words"), [
    (["--outages", "5000", "--outage-length", "10"],
     ["runs past the end", "(0 to 90.0 s)", "the latest start that fits is 80 s"]),
    (["--outages", "85", "--outage-length", "10"], ["10 s outage at 85 s runs past the end", "is 80 s"]),
    (["--outages", "50,80.5", "--outage-length", "10"], ["outage at 80.5 s runs past the end"]),
    (["--outages", "0", "--outage-length", "10"], ["starts before the navigator aligns at 45.1 s",
                                                  "from 45.1 to 80 s"]),
    (["--outages", "50,55", "--outage-length", "10"], ["the outages at 50 and 55 s overlap"]),
    (["--outages", "50", "--outage-length", "60"], ["too short for a 60 s outage"]),
    (["--outages", "nan"], ["--outages takes auto, real or comma-separated seconds"]),
    (["--outage-length", "nan"], ["--outage-length", "'nan'"]),
    (["--outage-length", "inf"], ["--outage-length", "'inf'"]),
    (["--outage-length", "0"], ["--outage-length", "greater than 0"]),
    (["--outage-length", "-5"], ["--outage-length"]),
    (["--count", "0"], ["--count", "whole number"]),
    (["--plots", "/proc/x"], ["cannot write plots to /proc/x"]),
])
def test_evaluate_refuses_before_the_methods_run(capture: Path, args: list[str], words: list[str]) -> None:
    r = navhil("evaluate", str(capture), "--methods", "kf", *args)
    refused(r, "evaluate", *words)
    assert r.stdout == ""


def test_evaluate_plots_into_a_file_is_refused(capture: Path) -> None:
    r = navhil("evaluate", str(capture), "--methods", "kf", "--outages", "50", "--outage-length", "10",
               "--plots", str(capture))
    refused(r, "evaluate", "is a file")
    assert r.stdout == ""


def test_evaluate_outages_that_fit_are_scored_as_given(capture: Path) -> None:
    # the latest start that fits, and one just after the alignment: both kept, at their full length
    r = navhil("evaluate", str(capture), "--methods", "kf", "--outages", "46,80", "--outage-length", "10",
               "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"{c} in --json"))
    assert [(o["start"], o["length"]) for o in out["outages"]] == [(46.0, 10.0), (80.0, 10.0)]
    assert all(o["methods"]["kf"]["rms"] > 0 for o in out["outages"])


def test_evaluate_prints_its_table_when_the_plots_fail_after_it(capture: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    plots = tmp_path / "plots"
    (plots / "outage_1.png").mkdir(parents=True)  # passes the check, cannot be replaced by a PNG
    r = navhil("evaluate", str(capture), "--methods", "kf", "--outages", "50", "--outage-length", "10",
               "--plots", str(plots))
    refused(r, "evaluate", "cannot write", "outage_1.png")
    table = r.stdout.splitlines()
    assert table[-2].split()[:3] == ["Out.", "1", "50"] and table[-1].startswith("Mean")
    assert [p.name for p in plots.iterdir()] == ["outage_1.png"]  # no temporary left behind


# -- navhil batch --------------------------------------------------------------------------------------------

@pytest.fixture
def folder(tmp_path: Path, capture: Path) -> Path:
    d = tmp_path / "in"
    d.mkdir()
    shutil.copy(capture, d / "a.mcap")
    return d


@pytest.mark.parametrize(("args", "words"), [
    (["--run", "info", "--workers", "0"], ["--workers", "whole number greater than 0"]),
    (["--run", "info", "--scheduler", "foo"], ["not a scheduler address: foo"]),
    (["--run", "info", "--scheduler", "foo://host:8786"], ["not a scheduler address"]),
    (["--run", "info", "--scheduler", "tcp://host"], ["not a scheduler address"]),
    (["--run", "info", "--timeout", "nan"], ["--timeout"]),
    (["--run", "info", "--table", "/proc/x.csv"], ["cannot write /proc/x.csv"]),
    (["--run", "evaluate", "--methods", "nosuch"], ["unknown method nosuch"]),
    (["--run", "evaluate", "--outage-starts", "nan"], ["--outage-starts takes"]),
    (["--run", "evaluate", "--outage-length", "inf"], ["--outage-length"]),
    (["--run", "evaluate", "--outages", "0"], ["--outages"]),
])
def test_batch_refuses_before_a_cluster_starts(folder: Path, args: list[str], words: list[str]) -> None:
    r = navhil("batch", str(folder), "--no-progress", *args, timeout=120.0)  # --workers 0 used to hang
    refused(r, "batch", *words)
    assert r.stdout == ""


# -- navhil decode, info, log --config -----------------------------------------------------------------------

@pytest.fixture
def pty_port() -> Iterator[str]:
    master, slave = os.openpty()
    try:
        yield os.ttyname(slave)
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize(("args", "words"), [
    (["--duration", "-1"], ["--duration", "greater than 0"]),
    (["--duration", "nan"], ["--duration"]),
    (["--duration", "0"], ["--duration"]),
    (["--baud", "0"], ["--baud"]),
])
def test_decode_from_a_port_refuses_a_bad_duration_or_baud(pty_port: str, args: list[str], words: list[str]
                                                           ) -> None:
    r = navhil("decode", "--device", "imu440", "--port", pty_port, *args)
    refused(r, "decode", *words)
    assert r.stdout == ""


@pytest.mark.parametrize("factor", ["0", "1", "-2", "nan", "inf"])
def test_info_refuses_a_gap_factor_that_is_not_above_1(capture: Path, factor: str) -> None:
    r = navhil("info", str(capture), "--gap-factor", factor)
    refused(r, "info", "--gap-factor", "greater than 1")
    assert r.stdout == ""


@pytest.mark.parametrize(("text", "words"), [
    (b'[gps]\nport = "/dev/null"\nbaud = 0\n', ["[gps] baud", "above 0", "not 0"]),
    (b'[imu]\nport = "/dev/null"\nbaud = -9600\n', ["[imu] baud"]),
    (b'[compass]\nport = "/dev/null"\nrate_hz = inf\n', ["[compass] rate_hz", "not inf"]),
    (b'duration = nan\n[gps]\nport = "/dev/null"\n', ["duration must be a finite number above 0"]),
    (b'declination_deg = nan\n[gps]\nport = "/dev/null"\n', ["declination_deg must be a finite number"]),
    (b'output = "\xff\xfe.mcap"\n[gps]\nport = "/dev/null"\n', ["not UTF-8 text (byte 10)"]),
])
def test_log_refuses_a_config_file_it_cannot_use(tmp_path: Path, text: bytes, words: list[str]) -> None:
    config = tmp_path / "rig.toml"
    config.write_bytes(text)
    r = navhil("log", "--config", str(config), "-o", str(tmp_path / "drive.mcap"), "--quiet")
    refused(r, "log", str(config), *words)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rig.toml"]


# -- navhil import -------------------------------------------------------------------------------------------

def _edit_line(path: Path, number: int, edit) -> None:
    lines = path.read_bytes().split(b"\n")
    lines[number - 1] = edit(lines[number - 1])
    path.write_bytes(b"\n".join(lines))


@pytest.mark.parametrize(("name", "line", "edit"), [
    ("imu_1934.csv", 50, lambda s: b"nan" + s[s.index(b","):]),
    ("imu_1934.csv", 70, lambda s: s[:s.rindex(b",")] + b",inf"),
    ("imu_1934.csv", 1000, lambda s: s.replace(b",", b",-inf,", 1).rsplit(b",", 1)[0]),
    ("gnss_1934_sf.pos", 40, lambda s: s.replace(s.split()[2], b"nan", 1)),  # the latitude
])
def test_import_rtklibexplorer_refuses_a_value_that_is_not_a_number(tmp_path: Path, name: str, line: int,
                                                                    edit) -> None:
    data = tmp_path / "drive"
    shutil.copytree(RTK, data)
    _edit_line(data / name, line, edit)
    out = tmp_path / "rtk.mcap"
    r = navhil("import", "rtklibexplorer", str(data), "-o", str(out), "--no-progress")
    refused(r, "import", f"{name}: line {line}: a value that is not a finite number")
    assert not out.exists() and list(tmp_path.iterdir()) == [data]


def test_import_rtklibexplorer_refuses_a_solution_file_that_is_not_text(tmp_path: Path) -> None:
    data = tmp_path / "drive"
    shutil.copytree(RTK, data)
    _edit_line(data / "gnss_1934_sf.pos", 40, lambda s: s[:10] + b"\xff\xfe" + s[12:])
    r = navhil("import", "rtklibexplorer", str(data), "-o", str(tmp_path / "rtk.mcap"), "--no-progress")
    refused(r, "import", "gnss_1934_sf.pos: not a text file")
    assert list(tmp_path.iterdir()) == [data]


def test_import_wid_refuses_a_value_that_is_not_a_number(tmp_path: Path) -> None:
    trial = tmp_path / "trial01"
    trial.mkdir()
    rows = [", ".join(str(float(k + c)) for c in range(11)) for k in range(150)]
    rows[120] = rows[120].replace("121.0", "inf", 1)
    header = "sep=,\nPacketCounter,SampleTimeFine,a,b,c,d,e,f,g,h,i,\n"
    (trial / "CAR.csv").write_text(header + "\n".join(rows))
    (trial / "GNSS.csv").write_text("Timestamp\n")
    out = tmp_path / "wid.mcap"
    r = navhil("import", "wid", str(trial), "-o", str(out), "--no-progress")
    refused(r, "import", "CAR.csv: line 123: a value that is not a finite number")
    assert not out.exists()


# -- navhil export and plot ----------------------------------------------------------------------------------

def test_export_refuses_an_output_it_cannot_or_must_not_write(capture: Path, tmp_path: Path) -> None:
    before = capture.read_bytes()
    refused(navhil("export", str(capture), "--topic", "/imu", "--csv", "-o", "/proc/x.csv"), "export",
            "cannot write /proc/x.csv")
    refused(navhil("export", str(capture), "--topic", "/imu", "--csv", "-o", str(capture)), "export",
            "is also an input")
    refused(navhil("export", str(capture), "--topic", "/imu", "--csv", "-o", str(tmp_path)), "export",
            "is a directory")
    assert capture.read_bytes() == before and list(tmp_path.iterdir()) == []


def test_plot_refuses_a_folder_it_cannot_write(capture: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    refused(navhil("plot", str(capture), "-o", "/proc/x"), "plot", "cannot write plots to /proc/x")
    refused(navhil("plot", str(capture), "-o", str(capture)), "plot", "is a file")
    refused(navhil("plot", str(capture), "-o", str(capture / "sub")), "plot", "is not a folder")
    file = tmp_path / "f"
    file.write_text("")
    refused(navhil("plot", str(capture), "-o", str(file / "a" / "b")), "plot", "cannot make")


def test_demo_refuses_more_seconds_than_its_drive_has(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "tools.cli", "demo", "--seconds", "1e30", "--out",
                        str(tmp_path / "demo")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "the suburban drive has" in r.stderr, r.stderr
    assert not list((tmp_path / "demo").glob("*.mcap*"))  # no logger was started
