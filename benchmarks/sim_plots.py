"""Figures of the simulation for the README.

    python benchmarks/sim_plots.py [--out benchmarks/figures] [--seed 1]

``sim_static_gyro.png``: two minutes of an IMU-440 standing with the engine idling, the three gyros as
the S1 packets report them against the truth (Earth rate only); ``sim_drive.png``: the suburban
scenario's route with its zones (GPS blocked in tunnels and on bridges, degraded in the urban canyon,
compass disturbed in magnetic zones) and the epochs where the simulated Superstar II had no fix.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from firmware_sim.errors import IMU440, imu_output
from firmware_sim.gps_model import SUPERSTAR2
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from firmware_sim.trajectory import generate
from fusion import earth

ZONE_STYLE = {"tunnel": ("tab:red", "tunnel (no GPS)"), "bridge": ("tab:orange", "bridge (no GPS)"),
              "urban-canyon": ("tab:purple", "urban canyon (GPS degraded)"),
              "magnetic": ("tab:brown", "magnetic disturbance (compass)")}


def static_gyro(out: Path, seed: int) -> None:
    sc = scenario_from_dict({"name": "static", "segments": [{"kind": "standstill", "duration": 120}],
                             "start": {"lat": 31.93, "lon": 118.81, "height": 18.0}})
    truth = generate(sc, 100.0)
    imu = imu_output(truth, IMU440, seed=seed)
    _, w_true = truth.sensor_axes()
    fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, ("x (forward)", "y (right)", "z (down)"), strict=True)):
        ax.plot(truth.t, np.degrees(imu.gyro[:, i]), lw=0.4, color="tab:blue", label="IMU-440 S1 (simulated)")
        ax.plot(truth.t, np.degrees(w_true[:, i]), lw=1.2, color="k", label="truth (Earth rate)")
        ax.set_ylabel(f"gyro {name}\n(deg/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title("Static IMU-440, engine idling: white noise, bias, vibration, S1 quantisation "
                      f"({np.degrees(IMU440.gyro.resolution) * 1e3:.1f} mdeg/s steps)", fontsize=9)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(out / "sim_static_gyro.png", dpi=110)
    plt.close(fig)


def suburban(out: Path, seed: int) -> None:
    d = drive("suburban", seed=seed)
    truth = d.trajectory
    rm, rn = earth.radii(truth.lat[0])
    east = (truth.lon - truth.lon[0]) * (rn + truth.height[0]) * np.cos(truth.lat[0]) / 1e3
    north = (truth.lat - truth.lat[0]) * (rm + truth.height[0]) / 1e3
    fig, (ax, tl) = plt.subplots(1, 2, figsize=(11, 7), gridspec_kw={"width_ratios": [1, 1.6]})
    ax.plot(east, north, color="0.6", lw=1.0, label="route (truth)")
    tl.plot(truth.t / 60, truth.speed * 3.6, color="0.4", lw=0.8, label="speed (truth)")
    seen = set()
    for z in truth.scenario.zones:
        inside = (truth.distance >= z.start) & (truth.distance < z.start + z.length)
        color, label = ZONE_STYLE[z.kind]
        first = z.kind not in seen
        ax.plot(east[inside], north[inside], color=color, lw=7, alpha=0.6, solid_capstyle="butt",
                label=label if first else None)
        tl.axvspan(truth.t[inside][0] / 60, truth.t[inside][-1] / 60, color=color, alpha=0.35,
                   label=label if first else None)
        seen.add(z.kind)
    lost = ~d.gps.valid & (d.gps.t > SUPERSTAR2.ttff)  # before the first fix is no outage
    k = np.searchsorted(truth.t, d.gps.t[lost])
    ax.plot(east[k], north[k], "k.", ms=2, label="epochs without a GPS fix")
    tl.plot(d.gps.t[lost] / 60, np.full(lost.sum(), -4.0), "k|", ms=6, label="epochs without a GPS fix")
    ax.plot(east[0], north[0], "go", label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.grid(alpha=0.3)
    tl.set_xlabel("time (min)")
    tl.set_ylabel("speed (km/h)")
    tl.grid(alpha=0.3)
    tl.legend(fontsize=8, loc="upper right")
    fig.suptitle(f"suburban scenario: {truth.distance[-1] / 1e3:.1f} km in {truth.t[-1] / 60:.0f} min; "
                 f"{len(d.metadata['gps_outages']) - 1} GPS outages after the first fix (seed {seed})",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "sim_drive.png", dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "figures")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    static_gyro(args.out, args.seed)
    suburban(args.out, args.seed)
    print(f"wrote {args.out / 'sim_static_gyro.png'} and {args.out / 'sim_drive.png'}")


if __name__ == "__main__":
    main()
