"""Which of the IMU's errors make the outage error, and which of them a learner could take away.

    OPENBLAS_NUM_THREADS=1 python benchmarks/error_sources.py [--seed 1] [--count 8] [--methods kf,...]
    OPENBLAS_NUM_THREADS=1 python benchmarks/error_sources.py --wheel-speed [--seed 1] [--scenario urban-ring]

The suburban drive of unit ``--seed`` (same trajectory, GPS and compass draws every time), with the
IMU-440 model (``firmware_sim.errors.IMU440``) as simulated and with its error sources switched off in
turn; ``--count`` outages of 45 s (``fusion.outages.auto_outages``) through ``fusion.outages.evaluate``,
as ``hybrid_tables.py`` places and runs them.
Every other draw stays as it was (each source draws from its own stream), so a row differs from the
first only by the sources it removes.

Methods: ``kf``; ``kf-nhc`` (the vehicle constraints, no learner); ``lssvm-narx-kf`` as registered
(guarded, delta P_E learned in the window's axes: ``fusion.hybrid.HybridConfig``); and unguarded, as the
paper runs it, in the paper's east-north-up axes (``/paper``) and in the window's axes (``/window``).

A learner can only take away the part of delta P_E that repeats from window to window. White noise
(angle and velocity random walk) integrates into a position error that does not; the rows without it
show what the systematic errors leave, and whether the learner then beats the KF. The perfect IMU's row
is the floor the GPS's own error at the outage's start and KF1's hand-over set, whatever the IMU.
Prints mean RMS (m) per variant and method, and each as a fraction of the KF's.

``--wheel-speed``: why ``kf-nhc-odo``'s error still grows inside an outage. The drive (urban-ring by
default, with its own outages stretched to 45 s as ``odometer_tables.py --urban`` runs it) with the IMU
and the wheel-speed signal as simulated and with their errors switched off in turn; per variant the
mean growth (error at the outage's end minus at its start) and the mean of its parts at the end along
the direction of travel and across it (a speed error against a heading error), then per outage of the
drive as simulated its growth, parts, heading change and distance.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os

import numpy as np
from hybrid_tables import evaluate as mean_rms  # the benchmark beside this one (run as a script from here)
from hybrid_tables import method_list

from firmware_sim.errors import IMU440, ImuModel
from firmware_sim.streams import drive
from fusion import constraints, earth, hybrid
from fusion import methods as registry

SYSTEMATIC = ("bias_instability", "gm_sigma", "turn_on_bias", "scale_factor", "misalignment", "temp_coeff")


def off(*fields: str, vibration: bool = True) -> ImuModel:
    """IMU440 with ``fields`` of both triads zeroed (and without vibration unless ``vibration``)."""
    zero = {f: 0.0 for f in fields}
    return IMU440.replace(gyro=zero, accel=zero, **({} if vibration else {"vibration": None}))


VARIANTS: dict[str, ImuModel] = {
    "IMU-440 as simulated": IMU440,
    "no vibration": off(vibration=False),
    "no white noise, no vibration": off("random_walk", vibration=False),
    "no white noise, vibration, flicker": off("random_walk", "bias_instability", vibration=False),
    "white noise only": off(*SYSTEMATIC, vibration=False),
    "perfect IMU (quantised)": off("random_walk", *SYSTEMATIC, vibration=False),
}
METHODS = ("kf", "kf-nhc", "lssvm-narx-kf", "lssvm-narx-kf/paper", "lssvm-narx-kf/window")


def register_unguarded() -> None:
    """``lssvm-narx-kf/paper`` and ``/window``: always predict, in ENU or in the window's axes."""
    for suffix, frame in (("paper", "enu"), ("window", "window")):
        config = hybrid.HybridConfig(guard=None, frame=frame)
        registry.register(f"lssvm-narx-kf/{suffix}",
                           lambda c, h=config: hybrid.method_parts("lssvm-narx-kf", c, h))


def _error_enu(sol: np.ndarray, truth: np.ndarray, i: int) -> np.ndarray:
    """Solution ``i``'s horizontal error east, north (m) against the truth at its time."""
    t = sol["t"][i]
    lat, lon = np.interp(t, truth["t"], truth["lat"]), np.interp(t, truth["t"], truth["lon"])
    rm, rn = earth.radii(float(lat))
    return np.array([(sol["lon"][i] - lon) * rn * math.cos(lat), (sol["lat"][i] - lat) * rm])


def outage_parts(sol: np.ndarray, truth: np.ndarray, a: float, b: float) -> dict[str, float]:
    """Inside outage [a, b): the growth of the horizontal error (m), the change of the error vector split
    along the direction of travel at the outage's end and across it (m, left positive), the truth's
    heading change (deg, unwrapped) and distance (m)."""
    inside = np.flatnonzero((sol["t"] >= a) & (sol["t"] < b))
    e0, e1 = _error_enu(sol, truth, inside[0]), _error_enu(sol, truth, inside[-1])
    ve, vn = (np.interp(sol["t"][inside[-1]], truth["t"], truth["vel_enu"][:, k]) for k in (0, 1))
    speed = math.hypot(ve, vn)
    fwd = np.array([ve, vn]) / speed if speed > 0.5 else np.array([math.nan, math.nan])
    d = e1 - e0
    span = (truth["t"] >= a) & (truth["t"] < b)
    course = np.unwrap(np.arctan2(truth["vel_enu"][span, 0], truth["vel_enu"][span, 1]))
    moving = np.hypot(truth["vel_enu"][span, 0], truth["vel_enu"][span, 1])
    driving = (moving[1:] > 2.0) & (moving[:-1] > 2.0)  # the course of a stopped car means nothing
    return {"growth": float(np.hypot(*e1) - np.hypot(*e0)), "along": float(d @ fwd),
            "across": float(fwd[0] * d[1] - fwd[1] * d[0]),
            "turn_deg": float(np.degrees(np.sum(np.abs(np.diff(course))[driving]))),
            "distance": float(np.sum(moving[:-1] * np.diff(truth["t"][span])))}


_estimate = constraints.MountEstimator.add


def _held(self: constraints.MountEstimator, nav: np.ndarray) -> None:
    """``MountEstimator.add`` for the variant whose mount is given and kept: nothing is learned."""


def wheel_speed_sources(scenario: str, seed: int, only: str | None = None) -> None:
    """The ``--wheel-speed`` table: module docstring; ``only``: comma-separated variant names to run."""
    from odometer_tables import frames_with_wheel_speed  # the benchmark beside this one

    from drivers.frames import HeadingFrame
    from firmware_sim.odometer import ODOMETER
    from fusion import navigator, outages

    exact = dataclasses.replace(ODOMETER, slip_per_accel=0.0, hard_slip_per_accel=0.0, scale=0.0,
                                latency=(0.0, 0.0), noise=0.0, quantum=1e-6)
    perfect = VARIANTS["perfect IMU (quantised)"]
    # (IMU, wheel speed, compass: as simulated / without its magnetic disturbances / left out in outages)
    variants = {"as simulated": (IMU440, ODOMETER, ""),
                "compass without magnetic disturbances": (IMU440, ODOMETER, "undisturbed"),
                "compass left out inside the outages": (IMU440, ODOMETER, "not in outages"),
                "perfect IMU": (perfect, ODOMETER, ""),
                "exact wheel speed (no slip or scale or latency or noise)": (IMU440, exact, ""),
                "the true mount held (not estimated)": (IMU440, ODOMETER, "true mount"),
                "GPS fixes on the truth (position and velocity)": (IMU440, ODOMETER, "exact GPS"),
                "GPS on the truth and no compass in the outages": (IMU440, ODOMETER, "exact GPS no compass"),
                "perfect IMU and no compass in the outages": (perfect, ODOMETER, "not in outages")}
    chosen = [v.strip() for v in only.split(",")] if only else list(variants)
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; {scenario} seed {seed}, "
          "its own outages stretched to 45 s, kf-nhc-odo; means over the outages (m)\n")
    print(f"{'variant':<52}{'RMS':>7}{'growth':>8}{'along':>8}{'across':>8}{'|along|':>8}{'|across|':>9}")
    first = None
    for name, (imu, odo, compass) in ((n, variants[n]) for n in chosen):
        d = drive(scenario, seed=seed, imu_model=imu, odometer=odo)
        if compass == "undisturbed":
            c = d.compass
            d = dataclasses.replace(d, compass=dataclasses.replace(
                c, heading=np.mod(c.heading - c.disturbance, 2.0 * math.pi), disturbance=0.0 * c.disturbance))
        if compass.startswith("exact GPS"):  # every valid fix at the truth of its time: no receiver error
            g, tr = d.gps, d.truth
            at = {k: np.interp(g.t, tr["t"], tr[k]) for k in ("lat", "lon", "height")}
            vel = np.stack([np.interp(g.t, tr["t"], tr["vel_enu"][:, k]) for k in range(3)], axis=1)
            ok = g.valid
            d = dataclasses.replace(d, gps=dataclasses.replace(
                g, lat=np.where(ok, at["lat"], g.lat), lon=np.where(ok, at["lon"], g.lon),
                height=np.where(ok, at["height"], g.height), vel_enu=np.where(ok[:, None], vel, g.vel_enu)))
        frames = frames_with_wheel_speed(d)
        config = navigator.NavConfig(declination=math.radians(d.metadata.get("declination_deg", 0.0)),
                                     vehicle_mount=(0.0, 0.0) if compass == "true mount" else None)
        # the simulated IMU sits square in the car: its mount is (0, 0); held, not replaced by the estimate
        constraints.MountEstimator.add = _held if compass == "true mount" else _estimate  # type: ignore
        t0 = frames[0].t
        span = min(frames[-1].t, float(d.truth["t"][-1])) - t0
        found = [(s, n) for s, n in outages.real_outages(outages.gps_fix_times(frames) - t0, 45.0)
                 if s + n <= span]
        if compass in ("not in outages", "exact GPS no compass"):
            frames = [f for f in frames if type(f) is not HeadingFrame
                      or not any(t0 + s <= f.t < t0 + s + n for s, n in found)]
        r = outages.evaluate(frames, d.truth, [s for s, _ in found], ["kf-nhc-odo"], [n for _, n in found],
                             config, keep_solutions=True)
        sol = r["solutions"]["kf-nhc-odo"]
        parts = [outage_parts(sol, d.truth, t0 + s, t0 + s + n) for s, n in found]
        col = {k: np.array([p[k] for p in parts]) for k in parts[0]}
        along, across = col["along"], col["across"]
        print(f"{name:<52}{r['mean']['kf-nhc-odo']['rms']:>7.2f}{col['growth'].mean():>+8.2f}"
              f"{np.nanmean(along):>+8.2f}{np.nanmean(across):>+8.2f}"
              f"{np.nanmean(np.abs(along)):>8.2f}{np.nanmean(np.abs(across)):>9.2f}", flush=True)
        if first is None:
            first = (found, parts)
    assert first is not None
    print(f"\nper outage, {chosen[0]}\n{'start s':>8}{'growth':>8}{'along':>8}{'across':>8}{'turn deg':>9}"
          f"{'dist m':>8}")
    for (s, _), p in zip(*first, strict=True):
        print(f"{s:>8.0f}{p['growth']:>+8.2f}{p['along']:>+8.2f}{p['across']:>+8.2f}{p['turn_deg']:>9.0f}"
              f"{p['distance']:>8.0f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--count", type=int, default=8)
    p.add_argument("--methods", default=",".join(METHODS))
    p.add_argument("--wheel-speed", action="store_true",
                   help="kf-nhc-odo's error growth inside the outages, with the error sources off in turn")
    p.add_argument("--scenario", default="urban-ring", help="with --wheel-speed: the drive")
    p.add_argument("--variants", help="with --wheel-speed: comma-separated names of the variants to run")
    args = p.parse_args()
    if args.wheel_speed:
        wheel_speed_sources(args.scenario, args.seed, args.variants)
        return
    register_unguarded()
    methods = method_list(args.methods)
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}; suburban, seed "
          f"{args.seed}, {args.count} outages of 45 s; mean RMS (m), and / KF\n")
    width = max(*(len(m) for m in methods), len("00.0 (0.00)")) + 2  # a cell: mean RMS and its / KF
    print(f"{'IMU':<36}" + "".join(f"{m:>{width}}" for m in methods))
    for name, model in VARIANTS.items():
        rms = mean_rms(name, drive("suburban", seed=args.seed, imu_model=model), methods, args.count, True)
        kf = rms.get("kf", math.nan)
        print(f"{name:<36}" + "".join(f"{rms[m]:>{width - 7}.1f} ({rms[m] / kf:4.2f})" for m in methods),
              flush=True)


if __name__ == "__main__":
    main()
