"""PNG figures, drawn by matplotlib (a dev dependency) into files only: ``pyplot`` imports it (one clear
error without it), ``save_png`` writes a figure whole or not at all, ``check_folder`` refuses a folder for
them before any work. ``plot`` draws a capture (``navhil plot``): the track (GPS fixes, fused solution,
truth) in a local east/north frame, the horizontal errors against the truth where the capture has one,
and the IMU channels (specific force and angular rate in the sensor's axes). The figures of ``navhil
evaluate --plots`` are in ``evaluate_plots``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from drivers.frames import ImuFrame
from tools.capture.atomic import cannot_make_files, replacing
from tools.capture.reader import Capture
from tools.errors import UserError

MAX_POINTS = 20000  # per line: a one-hour 100 Hz channel is thinned to this for drawing
COLORS = {"truth": "k", "fused": "tab:blue", "gps": "tab:orange"}


def pyplot(command: str = "plot") -> Any:
    """matplotlib.pyplot drawing to files only; one clear error when matplotlib is not installed."""
    try:
        import matplotlib
    except ImportError:
        raise UserError(f"navhil {command} needs matplotlib, which is not installed (pip install "
                        "matplotlib, or the dev extras: pip install -e .[dev])") from None
    matplotlib.use("Agg")  # files only, never a window
    import matplotlib.pyplot as plt

    return plt


def check_folder(path: str | Path, option: str) -> Path:
    """Refuse, before any work, a folder for plots that cannot be written: a file, or a folder (when it
    does not exist yet: the nearest one above it, where it would be made) in which no file can be made
    (``tools.capture.atomic.cannot_make_files``)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"{option} {path} is a file: give a folder for the plots")
    base = path
    while not base.is_dir():
        if base.exists() or base == base.parent:
            raise UserError(f"cannot make {path}: {base} is not a folder")
        base = base.parent
    refused = cannot_make_files(base)
    if refused is not None:
        raise UserError(f"cannot write plots to {path}: {refused}")
    return path


def load(path: str | Path) -> dict[str, Any]:
    """What the plots draw, as arrays: ``gps`` (t, lat, lon, height; rad, m), ``nav``/``truth``
    (SOLUTION_DTYPE), ``imu`` (t, accel[3], gyro[3])."""
    with Capture(path) as c:
        topics = c.topics()
        out: dict[str, Any] = {"complete": c.complete}
        if "/gps/fix" in topics:
            fixes = [(t, math.radians(m.latitude), math.radians(m.longitude), m.altitude)
                     for t, m in c.decoded("/gps/fix")]
            out["gps"] = np.array(fixes, dtype=float).reshape(-1, 4)
        out["truth"] = c.solutions("truth") if "/truth/fix" in topics else None
        out["nav"] = c.solutions("nav") if "/nav/fix" in topics else None
        if "/imu" in topics:
            rows = [(t, m.accel.x, m.accel.y, m.accel.z, m.gyro.x, m.gyro.y, m.gyro.z)
                    for t, m in c.decoded("/imu")]
        else:  # a capture with raw channels only: decode them
            rows = [(f.t, *f.accel, *f.gyro) for f in c.frames() if isinstance(f, ImuFrame)]
        out["imu"] = np.array(rows, dtype=float).reshape(-1, 7)
    return out


def _thin(a: np.ndarray) -> np.ndarray:
    step = max(1, math.ceil(len(a) / MAX_POINTS))
    return a[::step]


def plot(path: str | Path, out_dir: str | Path) -> tuple[list[Path], bool]:
    """Write track.png, errors.png (with a truth) and imu.png into ``out_dir``; returns their paths and
    whether the capture was complete."""
    plt = pyplot()
    from fusion.earth import llh_to_enu

    data = load(path)
    gps, nav, truth, imu = data.get("gps"), data["nav"], data["truth"], data["imu"]
    tracks = [(name, a) for name, a in (("truth", truth), ("fused", nav)) if a is not None and len(a)]
    if not tracks and (gps is None or not len(gps)) and not len(imu):
        raise UserError(f"{path}: nothing to plot (no GPS, solution, truth or IMU channel)")
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot make {out}: {e.strerror}") from None
    written = []
    if tracks or (gps is not None and len(gps)):
        ref = tracks[0][1][0] if tracks else None
        lat0, lon0, h0 = (ref["lat"], ref["lon"], ref["height"]) if ref is not None else gps[0, 1:4]
        enu = {name: np.asarray(llh_to_enu(a["lat"], a["lon"], a["height"], lat0, lon0, h0)).reshape(-1, 3)
               for name, a in tracks}
        if gps is not None and len(gps):
            enu["gps"] = np.asarray(llh_to_enu(gps[:, 1], gps[:, 2], gps[:, 3], lat0, lon0, h0)
                                    ).reshape(-1, 3)
        fig, ax = plt.subplots(figsize=(8, 8))
        for name, style in (("truth", dict(lw=1.5)), ("fused", dict(lw=1.0)),
                            ("gps", dict(ls="none", marker=".", ms=3))):
            if name in enu:
                e = _thin(enu[name])
                ax.plot(e[:, 0], e[:, 1], label=name, color=COLORS[name], **style)
        ax.set(xlabel="east (m)", ylabel="north (m)", title=f"track: {Path(path).name}", aspect="equal")
        ax.grid(True, alpha=0.3)
        ax.legend()
        written.append(save_png(fig, out / "track.png", plt))
        if truth is not None and len(truth) > 1:
            written += _errors(plt, path, truth, enu, gps, nav, out)
    if len(imu):
        written.append(_imu(plt, path, imu, out))
    return written, data["complete"]


def horizontal_error(truth_t: np.ndarray, truth_en: np.ndarray, t: np.ndarray, en: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal distance (m) of the east/north points ``en`` at times ``t`` (s) from the truth's track
    (``truth_en`` at ``truth_t``) interpolated to those times; only the epochs inside the truth's span."""
    inside = (t >= truth_t[0]) & (t <= truth_t[-1])
    ref = np.stack([np.interp(t[inside], truth_t, truth_en[:, k]) for k in (0, 1)], axis=1)
    return t[inside], np.hypot(*(en[inside, :2] - ref).T)


def _errors(plt: Any, path: str | Path, truth: np.ndarray, enu: dict[str, np.ndarray], gps: np.ndarray | None,
            nav: np.ndarray | None, out: Path) -> list[Path]:
    times = {"gps": None if gps is None else gps[:, 0], "fused": None if nav is None else nav["t"]}
    series = [(name, *horizontal_error(truth["t"], enu["truth"], t, enu[name])) for name, t in times.items()
              if t is not None and len(t) and name in enu]
    if not series:
        return []
    fig, ax = plt.subplots(figsize=(10, 4))
    for name, t, err in series:
        rms = float(np.sqrt(np.mean(err ** 2))) if len(err) else math.nan
        ax.plot(_thin(t), _thin(err), color=COLORS[name],
                label=f"{name}: RMS {rms:.2f} m, max {np.max(err, initial=0):.2f} m")
    ax.set(xlabel="t (s)", ylabel="horizontal error (m)", title=f"errors against truth: {Path(path).name}")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return [save_png(fig, out / "errors.png", plt)]


def _imu(plt: Any, path: str | Path, imu: np.ndarray, out: Path) -> Path:
    fig, (acc, gyr) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    thin = _thin(imu)
    for k, axis in enumerate("xyz"):
        acc.plot(thin[:, 0], thin[:, 1 + k], lw=0.6, label=axis)
        gyr.plot(thin[:, 0], thin[:, 4 + k], lw=0.6, label=axis)
    acc.set(ylabel="specific force (m/s²)", title=f"IMU (sensor axes): {Path(path).name}")
    gyr.set(xlabel="t (s)", ylabel="angular rate (rad/s)")
    for ax in (acc, gyr):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right")
    return save_png(fig, out / "imu.png", plt)


def save_png(fig: Any, path: Path, plt: Any) -> Path:
    """``fig`` as ``path`` (PNG, written whole or not at all), then closed."""
    try:
        with replacing(path) as part:
            fig.savefig(part, format="png", dpi=110, bbox_inches="tight")
    except OSError as e:
        raise UserError(f"cannot write {path}: {e.strerror}") from None
    finally:
        plt.close(fig)
    return path
