"""navhil evaluate on a simulated capture: its --json layout, errors that grow in an outage,
the table, plots, and one clear line for what a user can get wrong."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from drivers.frames import SolutionFrame
from firmware_sim.streams import drive
from tools.capture.evaluation import load
from tools.capture.simulated import write_capture
from tools.capture.writer import CaptureWriter
from tools.cli import main


def write_drive_capture(path: Path, scenario: str, seed: int, duration: float, truth: bool = True) -> Path:
    """A capture of a simulated drive: raw device streams, and truth at 10 Hz."""
    d = drive(scenario, seed=seed, duration=duration)
    with CaptureWriter(path, {"devices": d.devices, **d.metadata}, origin_ns=int(d.utc0 * 1e9)) as w:
        for device, schedule in d.streams.items():
            for t, data in schedule:
                w.raw(device, t, data)
        for r in d.truth[::10] if truth else ():
            w.frame(SolutionFrame("truth", "truth", float(r["t"]), float(r["lat"]), float(r["lon"]),
                                  float(r["height"]), tuple(map(float, r["vel_enu"])), float(r["roll"]),
                                  float(r["pitch"]), float(r["heading"])))
    return path


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_drive_capture(tmp_path_factory.mktemp("eval") / "suburban.mcap", "suburban", 3, 200.0)


def test_json_layout_and_errors_grow_inside_the_outage(capture: Path, capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    assert main(["evaluate", str(capture), "--methods", "kf", "--outages", "120", "--outage-length", "30",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    [row] = out["outages"]
    assert (row["start"], row["length"]) == (120.0, 30.0)
    kf = row["methods"]["kf"]
    assert set(kf) == {"max", "rms"} and 0 < kf["rms"] <= kf["max"]
    assert out["mean"]["kf"] == kf
    # with GPS the KF holds a few metres; 30 s on a MEMS IMU and a compass alone must drift further
    assert kf["max"] > 5.0


def test_table_and_plots(capture: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    assert main(["evaluate", str(capture), "--methods", "kf", "--outages", "120", "--outage-length", "30",
                 "--plots", str(tmp_path / "plots")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1].split() == ["outage", "start", "s", "kf"] and out[-1].startswith("Mean")
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["error_vs_time.png", "outage_1.png"]


@pytest.mark.parametrize(("args", "message"), [
    (["--methods", "nosuch"], "unknown method nosuch"),
    (["--outages", "ten"], "--outages takes auto"),
])
def test_user_mistakes_get_one_line(capture: Path, args: list[str], message: str,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", str(capture), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("navhil evaluate: ") and message in err and err.count("\n") == 1


def test_an_outage_without_a_solution_is_a_dash_and_null_not_nan(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    d = drive("suburban", seed=3, duration=90.0)  # first fix, and the alignment, at 45 s
    imu = [(t, data) for t, data in d.streams["imu440"] if not 60.0 <= t < 72.0]  # the IMU lost for 12 s
    path = write_capture(dataclasses.replace(d, streams={**d.streams, "imu440": imu}), tmp_path / "gap.mcap")
    argv = ["evaluate", str(path), "--methods", "kf", "--outages", "48,61", "--outage-length", "10"]
    assert main([*argv, "--json"]) == 1  # printed, but not every outage could be scored
    out = capsys.readouterr()
    result = json.loads(out.out, parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    scored, lost = (o["methods"]["kf"] for o in result["outages"])
    assert scored["rms"] > 0 and lost == {"max": None, "rms": None}
    assert result["mean"]["kf"] == {"max": None, "rms": None}
    assert out.err.strip() == ("navhil evaluate: warning: outage 2 at 61 s: no kf solution inside it (no IMU "
                               "data?): no error for it, and no mean")
    assert main(argv) == 1
    rows = capsys.readouterr().out.splitlines()
    assert rows[-2].split() == ["Out.", "2", "61", "-", "-"] and rows[-1].split() == ["Mean", "-", "-"]
    assert "nan" not in "".join(rows)


def test_a_capture_without_truth_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_drive_capture(tmp_path / "notruth.mcap", "suburban", 3, 20.0, truth=False)
    assert main(["evaluate", str(path)]) == 2
    assert "no /truth/* channels" in capsys.readouterr().err


WID = Path(__file__).parents[2] / "shared" / "data" / "wid-car"


@pytest.mark.skipif(not WID.is_dir(), reason="WID data only in ../shared/data")
def test_an_imported_120_hz_imu_is_evaluated_at_its_rate(tmp_path: Path) -> None:
    out = tmp_path / "wid02.mcap"
    assert main(["import", "wid", str(WID / "trial02"), "-o", str(out), "--no-progress"]) == 0
    _, _, config = load(out)
    assert config.imu_rate == pytest.approx(120.0, rel=1e-3) and config.epoch_samples == 6
