"""Plots of ``navhil evaluate --plots``: each outage's track like the paper's figures 8-13 (truth and every
method in local east/north metres around the outage) and every method's horizontal error in time."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fusion import earth
from fusion.outages import horizontal_error
from tools.cli.plots import pyplot, save_png
from tools.errors import UserError

MARGIN = 10.0  # s of track shown before and after each outage


def _en(sol: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    return np.asarray(earth.llh_to_enu(sol["lat"], sol["lon"], sol["height"], *origin))[..., :2]


def write_plots(result: dict[str, Any], out_dir: Path) -> list[Path]:
    """Write ``outage_N.png`` per outage and ``error_vs_time.png``; returns the paths."""
    plt = pyplot("evaluate --plots")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot make {out_dir}: {e.strerror}") from None
    truth, solutions, t0 = result["truth"], result["solutions"], result["t0"]
    written = []
    for i, row in enumerate(result["outages"], 1):
        a, b = t0 + row["start"], t0 + row["start"] + row["length"]
        sel = (truth["t"] >= a - MARGIN) & (truth["t"] <= b + MARGIN)
        if not sel.any():
            continue
        origin = (truth["lat"][sel][0], truth["lon"][sel][0], truth["height"][sel][0])
        fig, ax = plt.subplots(figsize=(6, 6))
        en = _en(truth[sel], origin)
        ax.plot(en[:, 0], en[:, 1], "k-", lw=2, label="reference")
        inside = sel & (truth["t"] >= a) & (truth["t"] <= b)
        en_in = _en(truth[inside], origin)
        ax.plot(en_in[:, 0], en_in[:, 1], "-", color="0.6", lw=6, alpha=0.4, label="GPS outage")
        for m, sol in solutions.items():
            s = sol[(sol["t"] >= a - MARGIN) & (sol["t"] <= b + MARGIN)]
            e = _en(s, origin)
            rms = row["methods"][m]["rms"]
            ax.plot(e[:, 0], e[:, 1], "-", lw=1, label=f"{m} (RMS {rms:.1f} m)")
        ax.set(xlabel="east (m)", ylabel="north (m)",
               title=f"Outage {i}: {row['start']:.0f} s + {row['length']:g} s")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=8)
        written.append(save_png(fig, out_dir / f"outage_{i}.png", plt))
    fig, ax = plt.subplots(figsize=(10, 4))
    for m, sol in solutions.items():
        ax.plot(sol["t"] - t0, horizontal_error(sol, truth), lw=0.8, label=m)
    for row in result["outages"]:
        ax.axvspan(row["start"], row["start"] + row["length"], color="0.85", zorder=0)
    ax.set(xlabel="time from start (s)", ylabel="horizontal error (m)", yscale="log",
           title="Horizontal error (shaded: GPS outages)")
    ax.legend(fontsize=8)
    written.append(save_png(fig, out_dir / "error_vs_time.png", plt))
    return written


