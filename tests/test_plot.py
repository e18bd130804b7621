"""navhil plot: track, errors against truth and IMU PNGs from a converted capture; a clear line without
matplotlib or without anything to plot."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from drivers.frames import SolutionFrame
from fusion.earth import llh_to_enu
from tests.test_convert import UTC0, make_dumps
from tools.capture.convert import convert
from tools.capture.writer import CaptureWriter
from tools.cli import main
from tools.cli.plots import horizontal_error, load

PNG = b"\x89PNG\r\n\x1a\n"


def _truth_capture(path: Path, seconds: int = 10) -> None:
    """The truth along the GPS dump's fixes (make_dumps: lat 0.5 + 1e-7 k rad), and a fused solution
    0.5 m east of it."""
    east = 0.5 / (6378137.0 * np.cos(0.5))  # rad of longitude per 0.5 m, to well under a mm here
    with CaptureWriter(path, {"source": "test"}, origin_ns=UTC0 * 10**9) as w:
        for k in range(seconds * 10 + 1):
            t = k / 10
            lat = 0.5 + 1e-7 * t
            w.frame(SolutionFrame("truth", "truth", t, lat, -1.5, 10.0, (0.0, 0.64, 0.0), 0, 0, 0))
            w.frame(SolutionFrame("navhil", "kf", t, lat, -1.5 + east, 10.0, (0.0, 0.64, 0.0), 0, 0, 0))


@pytest.fixture
def capture(tmp_path: Path) -> Path:
    pytest.importorskip("matplotlib")
    truth = tmp_path / "truth.mcap"
    _truth_capture(truth)
    out = tmp_path / "all.mcap"
    convert([*make_dumps(tmp_path / "in").values(), truth], out)
    return out


def test_plot_writes_the_track_errors_and_imu_pngs(capture: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "plots"
    assert main(["plot", str(capture), "-o", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["errors.png", "imu.png", "track.png"]
    for p in out.iterdir():
        assert p.read_bytes()[:8] == PNG and p.stat().st_size > 10_000
    assert "track.png" in capsys.readouterr().err


def test_what_the_plots_draw(capture: Path) -> None:
    data = load(capture)
    assert data["gps"].shape == (10, 4) and data["imu"].shape == (1000, 7) and len(data["truth"]) == 101
    truth, nav, gps = data["truth"], data["nav"], data["gps"]
    ref = (truth["lat"][0], truth["lon"][0], truth["height"][0])
    truth_en = np.asarray(llh_to_enu(truth["lat"], truth["lon"], truth["height"], *ref))
    nav_en = np.asarray(llh_to_enu(nav["lat"], nav["lon"], nav["height"], *ref))
    _, err = horizontal_error(truth["t"], truth_en, nav["t"], nav_en)
    np.testing.assert_allclose(err, 0.5, atol=2e-3)  # the fused track is 0.5 m east of the truth
    gps_en = np.asarray(llh_to_enu(gps[:, 1], gps[:, 2], gps[:, 3], *ref))
    t, err = horizontal_error(truth["t"], truth_en, gps[:, 0], gps_en)
    assert len(t) == 10 and np.max(err) < 1e-3  # the fixes lie on the truth


def test_plot_without_matplotlib_says_so(capture: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # what an environment without it gives: ImportError
    assert main(["plot", str(capture), "-o", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("navhil plot:") and "needs matplotlib" in err and "\n" not in err
    assert not (tmp_path / "p").exists()


def test_a_capture_with_nothing_to_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    path = tmp_path / "empty.mcap"
    with CaptureWriter(path, {"source": "test"}) as w:
        w.log(0.0, "info", "nothing here")
    assert main(["plot", str(path), "-o", str(tmp_path / "p")]) == 2
    assert "nothing to plot" in capsys.readouterr().err


def test_a_truncated_capture_is_plotted_up_to_its_end(capture: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(capture.read_bytes()[: capture.stat().st_size // 2])
    assert main(["plot", str(cut), "-o", str(tmp_path / "p")]) == 1
    assert "truncated" in capsys.readouterr().err.strip().splitlines()[-1]
    assert (tmp_path / "p" / "imu.png").read_bytes()[:8] == PNG
