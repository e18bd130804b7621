"""A whole drive as the bytes the three devices send: ``drive(scenario, seed)``.

The truth (``trajectory``) goes through the sensor models (``errors``, ``gps_model``, ``compass_model``)
and then through the simulated firmware (``devices``) at the rig's configuration:

| device | output | bytes / write | baud | line time | period | line busy |
|---|---|---|---|---|---|---|
| imu440 | S1, 100 Hz | 31 (24 + 7, docs/devices.md) | 115200 | 2.69 ms | 10 ms | 27 % |
| superstar2 | #20, 1 Hz | 77 (71 + 6, docs/devices.md) | 19200 | 40.1 ms | 1000 ms | 4 % |
| kvh | $HCHDM, 10 Hz | 19 (``$HCHDM,ddd.d,M*hh`` CR LF) | 4800 | 39.6 ms | 100 ms | 40 % |

(8N1: 10 bits a byte.) Beside them the vehicle's own CAN bus carries its wheel-based speed (J1939 CCVS1 at
10 Hz, ``odometer``), the messages a logger with ``--can`` records on ``/can/raw``. Each line carries
its stream with room to spare; ``line_use`` measures it on the actual schedule, and ``assemble`` refuses
a configuration that would make a device drop packets.
At 38400 baud (the IMU-440's assumed factory rate) S1 at 100 Hz would fill 81 % of the line.

The same seed gives the same bytes: each model draws from its own stream of one ``SeedSequence``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from drivers.frames import SOLUTION_DTYPE
from firmware_sim.compass_model import KVH_C100, CompassReadings, compass_headings
from firmware_sim.devices import Imu440, Kvh, Schedule, SimDevice, Superstar2
from firmware_sim.errors import IMU440, ImuModel, ImuSamples, imu_output
from firmware_sim.gps_model import SUPERSTAR2, GpsFixes, gps_fixes
from firmware_sim.odometer import ODOMETER, OdometerModel, messages, wheel_speeds
from firmware_sim.segments import Scenario, load_scenario
from firmware_sim.trajectory import Truth, generate

IMU_RATE = 100.0  # Hz: the truth is sampled at the IMU-440's output rate


@dataclass(frozen=True)
class Drive:
    """One drive, simulated or imported.

    ``truth``: the reference solution (``drivers.frames.SOLUTION_DTYPE``; t in s on the drive's clock,
    WGS-84 rad / m, ENU m/s, body x forward y left z up). ``imu``, ``gps``, ``compass``: the sensor
    values the devices report. ``streams``: per device (registry name) the writes ``(t_first_byte,
    bytes)``. ``devices``: per device ``{"baud", "settings"}`` as a capture's metadata holds them.
    ``metadata``: what was simulated or imported and how (JSON-ready). ``utc0``: UTC (POSIX s) at t = 0.
    ``trajectory``: the full truth of a simulated drive (None for an import). ``bus``: the vehicle bus's
    frames ``(t, can.Message)`` in time order (the wheel speed; empty when the drive has none).
    """

    truth: np.ndarray
    imu: ImuSamples
    gps: GpsFixes
    compass: CompassReadings
    streams: dict[str, Schedule]
    devices: dict[str, dict[str, Any]]
    metadata: dict[str, Any]
    utc0: float
    trajectory: Truth | None = None
    bus: tuple[tuple[float, can.Message], ...] = ()

    def rig(self) -> dict[str, SimDevice]:
        """Fresh devices at the rig's configuration over this drive's sensor values (for ``live``)."""
        return rig_devices(self.imu, self.gps, self.compass, self.utc0, _start(self.truth))


def drive(scenario: Scenario | str, seed: int = 0, duration: float | None = None,
          imu_model: ImuModel = IMU440, odometer: OdometerModel | None = ODOMETER) -> Drive:
    """The drive of ``scenario`` (object, shipped name or TOML path) with the sensors of unit ``seed``,
    the first ``duration`` s of it (all of it when None). ``imu_model``: the IMU's error model (another
    one, e.g. ``IMU440.replace(...)`` with error sources switched off, keeps every other draw);
    ``odometer``: the wheel-speed signal's (None: a vehicle bus without one). The odometer draws from a
    stream of its own after the other three, so adding or removing it changes no other sensor's values."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    truth = generate(sc, IMU_RATE)
    if duration is not None:
        truth = cut(truth, duration)
    s_imu, s_gps, s_cmp, s_odo = (int(s) for s in np.random.SeedSequence(seed).generate_state(4))
    imu = imu_output(truth, imu_model, seed=s_imu)
    gps = gps_fixes(truth, SUPERSTAR2, seed=s_gps)
    compass = compass_headings(truth, KVH_C100, seed=s_cmp)
    metadata = {
        "source": f"simulate {sc.name} seed {seed}",
        "synthesised": "everything: trajectory from the scenario's segments; IMU-440 error model "
                       "(firmware_sim.errors.IMU440), Superstar II fixes (gps_model.SUPERSTAR2), KVH C100 "
                       "headings (compass_model.KVH_C100); device firmware (firmware_sim.devices)",
        "scenario": sc.name, "seed": seed, "duration": float(truth.t[-1]),
        "zones": [{"kind": z.kind, "start_m": z.start, "length_m": z.length,
                   "t": _zone_times(truth, z.start, z.start + z.length)} for z in sc.zones],
        "gps_outages": outages(gps),
        "declination_deg": float(np.degrees(sc.start.declination)),
    }
    if imu_model != IMU440:
        metadata["imu_model"] = repr(imu_model)
    frames: list[tuple[float, can.Message]] = []
    if odometer is not None:
        wheel = wheel_speeds(truth, odometer, seed=s_odo)
        metadata["odometer"] = wheel.metadata()
        metadata["synthesised"] += "; wheel speed on the vehicle's CAN bus (firmware_sim.odometer)"
        frames = messages(wheel)
    return assemble(solution(truth), imu, gps, compass, sc.start.utc, metadata, trajectory=truth,
                    bus=frames)


def assemble(truth: np.ndarray, imu: ImuSamples, gps: GpsFixes, compass: CompassReadings, utc0: float,
             metadata: dict[str, Any], trajectory: Truth | None = None,
             bus: list[tuple[float, can.Message]] | None = None) -> Drive:
    """A drive from its sensor values: the devices at the rig's configuration stream them; ``utc0`` is the
    UTC (POSIX s) at t = 0; ``bus``: the vehicle bus's frames. Raises ValueError if a device could not
    keep up with its line."""
    devices = list(rig_devices(imu, gps, compass, utc0, _start(truth)).values())
    end = max(imu.t[-1], gps.t[-1], compass.t[-1]) + 1.0
    streams = {d.name: d.output(0.0, end) for d in devices}
    slow = [d.name for d in devices if d.dropped]
    if slow:
        raise ValueError(f"{', '.join(slow)}: the line cannot carry the output at its baud")
    use = {d.name: line_use(streams[d.name], d.baud) for d in devices}
    info = {d.name: {"baud": d.baud, "settings": d.settings} for d in devices}
    return Drive(truth, imu, gps, compass, streams, info, {**metadata, "line": use}, utc0, trajectory,
                 tuple(bus or ()))


def rig_devices(imu: ImuSamples, gps: GpsFixes, compass: CompassReadings, utc0: float,
                start: tuple[float, float, float] | None = None) -> dict[str, SimDevice]:
    """The three devices at the rig's configuration, by registry name; ``start`` (lat, lon rad, height m)
    is the position the GPS receiver has stored at power-up."""
    devices: list[SimDevice] = [Imu440(imu), Superstar2(gps, utc0, start), Kvh(compass)]
    return {d.name: d for d in devices}


def _start(truth: np.ndarray) -> tuple[float, float, float]:
    return float(truth["lat"][0]), float(truth["lon"][0]), float(truth["height"][0])


def line_use(schedule: Schedule, baud: int) -> dict[str, float]:
    """How much of the line (8N1) a schedule takes: the longest write's line time and the shortest gap
    between write starts (ms), the worst ratio of the two and the mean share of the line in use."""
    if not schedule:
        return {"line_time_ms": 0.0, "min_interval_ms": 0.0, "worst": 0.0, "mean": 0.0}
    t = np.array([s[0] for s in schedule])
    line = np.array([len(s[1]) for s in schedule]) * 10.0 / baud
    gaps = np.diff(t)
    span = t[-1] - t[0] + line[-1]
    return {"line_time_ms": float(line.max() * 1e3),
            "min_interval_ms": float(gaps.min() * 1e3) if len(gaps) else float("inf"),
            "worst": float((line[:-1] / gaps).max()) if len(gaps) else 0.0,
            "mean": float(line.sum() / span)}


def solution(truth: Truth) -> np.ndarray:
    """The truth as a ``SOLUTION_DTYPE`` array (position uncertainty 0)."""
    out = np.zeros(len(truth.t), SOLUTION_DTYPE)
    out["t"], out["lat"], out["lon"], out["height"] = truth.t, truth.lat, truth.lon, truth.height
    out["vel_enu"], out["roll"], out["pitch"] = truth.vel_enu, truth.roll, truth.pitch
    out["heading"] = truth.heading
    return out


def cut(truth: Truth, duration: float) -> Truth:
    """The first ``duration`` s of a truth."""
    n = int(np.searchsorted(truth.t, duration, side="right"))
    if n < 2:
        raise ValueError(f"duration {duration} s leaves less than two samples")
    arrays = {f.name: getattr(truth, f.name)[:n] for f in dataclasses.fields(truth)
              if isinstance(getattr(truth, f.name), np.ndarray)}
    return dataclasses.replace(truth, **arrays)


def outages(gps: GpsFixes) -> list[list[float]]:
    """The spans [start, end) (s) without a valid fix."""
    bad = ~gps.valid
    edges = np.flatnonzero(np.diff(np.r_[0, bad.astype(np.int8), 0]))
    dt = gps.t[1] - gps.t[0] if len(gps.t) > 1 else 1.0
    return [[float(gps.t[a]), float(gps.t[b - 1] + dt)] for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _zone_times(truth: Truth, d0: float, d1: float) -> list[float] | None:
    inside = np.flatnonzero((truth.distance >= d0) & (truth.distance < d1))
    return None if len(inside) == 0 else [float(truth.t[inside[0]]), float(truth.t[inside[-1]])]
