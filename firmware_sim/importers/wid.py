"""A WID (Wheel Inertial Dataset, ansfl/WID; cite Nemec et al., figshare 2024, doi:10.6084/m9.figshare.
27129999; no licence stated, so read only from ../shared/data) car trial as a ``Drive``: the chassis
Xsens DOT re-encoded as IMU-440 S1 packets at its own 120 Hz, the MRU-P's GNSS-RTK track as the truth and
as the source of the synthesised GPS and compass (``reference``).

Time (README "TIME BASE CAVEAT"): GNSS.csv rows are about 100 Hz (row index / 100 s, not its Timestamp
column). Its position changes every ~20 rows (5 Hz) with jitter of a few rows, so the fixes are put on a
straight-line fit of their row times against their 5 Hz epoch count. CAR.csv's SampleTimeFine (us,
wrapping at 2^32) is shifted onto that clock by the lag that best lines up the yaw rates of the two
IMUs (each levelled by its gravity at the start, +-10 s searched); the README finds the same lags from
|gyro| (0.25 s trial 02, 4.2 s trial 03, 5.8 s trial 04). The drive's clock starts (t = 0) where both
files have data and ends where one stops.

Axes: the DOT's mounting is not documented. Gravity over the first second (the car stands) levels it:
the rotation that takes the mean specific force to -z (IMU-440 z down); the yaw about that axis is the
one that best maps the DOT's levelled horizontal acceleration onto the car's forward and rightward
acceleration from the GNSS track (least squares, ``SMOOTH`` s averages, where the car moves); its
correlation goes to the metadata: trial 02 fits well (r about 0.8), the others poorly (r 0.3-0.6), and
their yaw is uncertain. Units: m/s^2 and deg/s -> rad/s. The reference has no velocity: it is the
derivative of the positions (averaged over ``VEL_SMOOTH`` s). Fixes with a jump faster than
``MAX_JUMP`` in and out (trial 06's spike) are dropped. No absolute time: UTC is ``UTC0``, a placeholder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.signal import correlate

from firmware_sim.importers.reference import (
    DatasetError,
    check_finite,
    imported_drive,
    imu_samples,
    reference_truth,
)
from firmware_sim.streams import Drive
from fusion import earth

CAR_FILE, GNSS_FILE = "CAR.csv", "GNSS.csv"
ROW_RATE = 100.0  # Hz, GNSS.csv rows
FIX_ROWS = 20  # rows per 5 Hz position fix
MAX_LAG = 10.0  # s
STILL = 1.0  # s at the start taken as standing (levelling)
SMOOTH = 2.0  # s, averaging of both accelerations for the yaw fit
VEL_SMOOTH = 1.0  # s
MIN_FIT_SPEED = 1.0  # m/s
MAX_JUMP = 15.0  # m/s
UTC0 = 1704067200.0  # 2024-01-01T00:00:00Z: WID has no absolute clock


def load(folder: str | Path, seed: int = 0) -> Drive:
    """The trial in ``folder`` (``CAR.csv`` and ``GNSS.csv``); ``seed`` draws the synthesised GPS and
    compass errors. Raises DatasetError naming what is missing or malformed."""
    folder = Path(folder)
    for name in (CAR_FILE, GNSS_FILE):
        if not (folder / name).is_file():
            raise DatasetError(f"{folder}: no {name} (is this a WID trial folder?)")
    t_car, acc, gyr = _car(folder / CAR_FILE)
    g = _table(folder / GNSS_FILE, skip=1, columns=13)
    t_row = np.arange(len(g)) / ROW_RATE
    level_car = _level(np.median(acc[t_car < t_car[0] + STILL], axis=0))
    level_ref = _level(np.median(g[t_row < STILL, 4:7], axis=0))
    lag = _lag(t_car, (gyr @ level_car.T)[:, 2], t_row, (np.radians(g[:, 7:10]) @ level_ref.T)[:, 2])
    t_car = t_car + lag
    t_fix, lat, lon, height = _fixes(g)
    vel = _velocity(t_fix, lat, lon, height)
    start, end = max(t_fix[0], t_car[0]), min(t_fix[-1], t_car[-1])
    keep = (t_fix >= start) & (t_fix <= end)
    truth = reference_truth(f"wid-{folder.name}", t_fix[keep] - start, lat[keep], lon[keep], height[keep],
                            vel[keep])
    psi, fit = _mount_yaw(t_car, acc @ level_car.T, truth, start)
    c, s = np.cos(psi), np.sin(psi)
    to_440 = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ level_car
    inside = (t_car >= start) & (t_car <= start + truth.t[-1])
    imu = imu_samples(t_car[inside] - start, acc[inside] @ to_440.T, gyr[inside] @ to_440.T)
    meta = {"source": "import wid", "dataset": f"WID {folder.name} (ansfl/WID; Nemec et al., Wheel-Mounted "
            "Inertial Datasets v6, figshare 2024, doi:10.6084/m9.figshare.27129999; no licence stated)",
            "truth": "MRU-P GNSS-RTK positions (TerraStar-C Pro), 5 Hz; velocity derived from them",
            "imu_rate_hz": float(1.0 / np.median(np.diff(imu.t))), "car_lag_s": float(lag),
            "imu_to_440": to_440.round(6).tolist(), "mount_yaw_deg": float(np.degrees(psi)),
            "mount_fit_r": fit, "utc": "placeholder 2024-01-01T00:00:00Z (no absolute time in WID)"}
    if min(fit) < 0.5:
        meta["warning"] = "mounting yaw fitted poorly (r < 0.5): heading of the IMU axes uncertain"
    return imported_drive(truth, imu, UTC0, seed, meta)


def _table(path: Path, skip: int, columns: int) -> np.ndarray:
    try:
        data = np.genfromtxt(path, delimiter=",", skip_header=skip, usecols=range(columns))
    except ValueError as e:
        raise DatasetError(f"{path}: {e}") from None
    if data.ndim != 2 or len(data) < 100 or np.isnan(data).all(axis=0).any():
        raise DatasetError(f"{path}: expected {columns} numeric columns")
    check_finite(data, path, skip + 1)  # line numbers as long as the file has no blank lines
    return data


def _car(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CAR.csv without its ``sep=`` line, header and all-zero first row: time (s from the first
    sample), specific force (m/s^2) and rate (rad/s) in the DOT's axes."""
    rows = _table(path, skip=2, columns=11)[1:]
    fine = np.unwrap(rows[:, 1], period=2.0**32)
    return (fine - fine[0]) / 1e6, rows[:, 5:8], np.radians(rows[:, 8:11])


def _level(f0: np.ndarray) -> np.ndarray:
    """The rotation taking the direction of ``f0`` (specific force at rest) to -z: a sensor with z up is
    first turned over about its x axis, then the small rotation that is left (Rodrigues)."""
    flip = np.diag([1.0, -1.0, -1.0]) if f0[2] > 0 else np.eye(3)
    u = flip @ f0 / np.linalg.norm(f0)
    down = np.array([0.0, 0.0, -1.0])
    v, c = np.cross(u, down), float(u @ down)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return (np.eye(3) + k + k @ k / (1.0 + c)) @ flip


def _lag(t_a: np.ndarray, a: np.ndarray, t_b: np.ndarray, b: np.ndarray) -> float:
    """The shift (s) to add to ``t_a`` that best lines ``a`` up with ``b`` (cross-correlation on a
    100 Hz grid, within +-MAX_LAG)."""
    grid = np.arange(0.0, max(t_a[-1], t_b[-1]), 1.0 / ROW_RATE)
    x = np.interp(grid, t_a, uniform_filter1d(a, 50), left=0.0, right=0.0)
    y = np.interp(grid, t_b, uniform_filter1d(b, 50), left=0.0, right=0.0)
    cc = correlate(y - y.mean(), x - x.mean(), mode="full", method="fft")
    lags = np.arange(-len(x) + 1, len(y)) / ROW_RATE
    near = np.abs(lags) <= MAX_LAG
    return float(lags[near][np.argmax(cc[near])])


def _fixes(g: np.ndarray) -> tuple[np.ndarray, ...]:
    """The rows where the position changes, on a straight-line 5 Hz clock, outliers dropped: t (s),
    lat, lon (rad), height (m)."""
    rows = np.r_[0, np.flatnonzero(np.any(np.diff(g[:, 1:4], axis=0) != 0, axis=1)) + 1]
    epoch = np.r_[0, np.cumsum(np.maximum(1, np.round(np.diff(rows) / FIX_ROWS)))]
    slope, intercept = np.polyfit(epoch, rows / ROW_RATE, 1)
    t = intercept + slope * epoch
    lat, lon, height = np.radians(g[rows, 1]), np.radians(g[rows, 2]), g[rows, 3]
    e, n = _local(lat, lon, height)
    step = np.hypot(np.diff(e), np.diff(n)) / np.diff(t)
    jump = np.r_[False, (step[:-1] > MAX_JUMP) & (step[1:] > MAX_JUMP), False]
    return t[~jump], lat[~jump], lon[~jump], height[~jump]


def _local(lat: np.ndarray, lon: np.ndarray, height: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rm, rn = earth.radii(lat)
    return (lon - lon[0]) * (rn + height) * np.cos(lat), (lat - lat[0]) * (rm + height)


def _velocity(t: np.ndarray, lat: np.ndarray, lon: np.ndarray, height: np.ndarray) -> np.ndarray:
    e, n = _local(lat, lon, height)
    size = max(1, round(VEL_SMOOTH / np.median(np.diff(t))))
    return np.stack([uniform_filter1d(np.gradient(x, t), size) for x in (e, n, height)], axis=1)


def _mount_yaw(t_car: np.ndarray, levelled: np.ndarray, truth, start: float) -> tuple[float, list[float]]:
    """Yaw (rad, about the levelled z down) taking the DOT's horizontal axes to forward / right, and the
    correlation of each fitted axis with the track's forward and rightward acceleration."""
    grid = np.arange(truth.t[0], truth.t[-1], 0.1)
    ve, vn = (np.interp(grid, truth.t, truth.vel_enu[:, i]) for i in (0, 1))
    size = round(SMOOTH / 0.1)
    ve, vn = uniform_filter1d(ve, size), uniform_filter1d(vn, size)
    ae, an = np.gradient(ve, grid), np.gradient(vn, grid)
    course = np.arctan2(ve, vn)
    fwd = ae * np.sin(course) + an * np.cos(course)
    right = ae * np.cos(course) - an * np.sin(course)
    box = max(1, round(SMOOTH / np.median(np.diff(t_car))))
    x, y = (np.interp(grid + start, t_car, uniform_filter1d(levelled[:, i], box)) for i in (0, 1))
    m = np.hypot(ve, vn) > MIN_FIT_SPEED
    x, y, fwd, right = x[m], y[m], fwd[m], right[m]
    psi = float(np.arctan2(np.sum(x * right - y * fwd), np.sum(x * fwd + y * right)))
    c, s = np.cos(psi), np.sin(psi)
    r = [float(np.corrcoef(c * x - s * y, fwd)[0, 1]), float(np.corrcoef(s * x + c * y, right)[0, 1])]
    return psi, r
