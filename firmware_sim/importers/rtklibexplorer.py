"""rtklibexplorer's drive 0708 (github.com/rtklibexplorer/GNSS_IMU, BSD-3; README in the data folder) as
a ``Drive``: its real MEMS IMU re-encoded as IMU-440 S1 packets, its RTK solution as the truth and as
the source of the synthesised GPS and compass (``reference``).

Time (README "Time alignment"): every IMU line's arrival time comes from the RTKLIB time-tag file,
interpolating its (ms since start, byte offset) records at the line's end offset, the offsets counting
two bytes per line end (the log had CRLF, this CSV has LF: without that the clock drifts 2 %). The
device tick is smooth where arrival times jitter (5 ms), so the IMU time is a straight-line fit of
arrival time against tick, plus the logging delay of -0.125 s (the author's ``imu_t_off``, confirmed
by the README's cross-correlation). The first and last lines are skipped (they may be partial). GPST
becomes UTC by the 18 leap seconds of 2025. The drive's clock starts (t = 0) at the first IMU sample;
solution epochs before it are dropped, IMU samples after the last epoch too.

Axes: the IMU's x back, y right, z up -> IMU-440 x forward, y right, z down is diag(-1, 1, -1); the small
mounting misalignment (about 5 deg yaw, 7 deg pitch) stays in the data, as in a real installation.
Units: g -> m/s^2 (9.80665), deg/s -> rad/s.
"""

from __future__ import annotations

import calendar
import struct
from pathlib import Path

import numpy as np

from firmware_sim.importers.reference import (
    DatasetError,
    G,
    check_finite,
    imported_drive,
    imu_samples,
    reference_truth,
)
from firmware_sim.streams import Drive

IMU_FILE, TAG_FILE, POS_FILE = "imu_1934.csv", "imu_1934.csv.tag", "gnss_1934_sf.pos"
IMU_DELAY = -0.125  # s, the author's imu_t_off
LEAP_SECONDS = 18  # GPST - UTC in 2025
TO_440 = np.array([-1.0, 1.0, -1.0])
_TAG_HEADER = 60


def load(folder: str | Path, seed: int = 0) -> Drive:
    """The drive in ``folder`` (the three files of the dataset); ``seed`` draws the synthesised GPS and
    compass errors. Raises DatasetError naming what is missing or malformed."""
    folder = Path(folder)
    for name in (IMU_FILE, TAG_FILE, POS_FILE):
        if not (folder / name).is_file():
            raise DatasetError(f"{folder}: no {name} (is this rtklibexplorer's drive_0708 folder?)")
    rows, t_imu = _imu(folder)
    pos = _solution(folder / POS_FILE)
    t = pos[:, 0] - t_imu[0]
    keep = t >= 0.0
    lat, lon, height = np.radians(pos[keep, 1]), np.radians(pos[keep, 2]), pos[keep, 3]
    vel_enu = pos[keep][:, [5, 4, 6]]  # the file has vn, ve, vu
    truth = reference_truth("rtklibexplorer-drive0708", t[keep], lat, lon, height, vel_enu)
    ti = t_imu - t_imu[0]
    inside = ti <= truth.t[-1]
    imu = imu_samples(ti[inside], rows[inside, 0:3] * G * TO_440, np.radians(rows[inside, 3:6]) * TO_440)
    meta = {"source": "import rtklibexplorer", "dataset": "rtklibexplorer GNSS_IMU drive_0708 (BSD-3, "
            "Copyright (c) 2025 rtklibexplorer), TDK ICM-45686 IMU and u-blox X20 RTK",
            "gpst_start": float(t_imu[0]), "truth": "RTKLIB RTK solution (Q=1 fixed 99.6 %), 4 Hz",
            "imu_axes": "x back, y right, z up -> IMU-440 x forward, y right, z down: diag(-1, 1, -1)",
            "imu_rate_hz": 100.0, "imu_delay_s": IMU_DELAY}
    return imported_drive(truth, imu, float(t_imu[0]) - LEAP_SECONDS, seed, meta)


def _imu(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """The IMU rows (accel g, gyro deg/s, tick ms) without the first and last line, and each row's GPST
    (s since 1970 on the GPS scale)."""
    lines = (folder / IMU_FILE).read_bytes().split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    try:
        rows = np.array([[float(x) for x in line.split(b",")] for line in lines[1:-1]])
    except ValueError as e:
        raise DatasetError(f"{folder / IMU_FILE}: {e}") from None
    if rows.ndim != 2 or rows.shape[1] != 7 or len(rows) < 100:
        raise DatasetError(f"{folder / IMU_FILE}: expected 7 columns, 100 Hz rows")
    check_finite(rows, folder / IMU_FILE, 2)  # lines[0] is skipped
    start, ms, offset = _tag(folder / TAG_FILE)
    # End of each line in the logged (CRLF) byte count: LF file offset + one CR per line so far.
    ends = np.cumsum([len(line) + 2 for line in lines])[1:-1]
    arrival = np.interp(ends, offset, ms) / 1000.0
    tick = rows[:, 6]
    slope, intercept = np.polyfit(tick - tick[0], arrival, 1)
    return rows, start + intercept + slope * (tick - tick[0]) + IMU_DELAY


def _tag(path: Path) -> tuple[float, np.ndarray, np.ndarray]:
    """RTKLIB TIMETAG: GPST start (s since 1970, GPS scale) and the (ms since start, byte offset) records."""
    raw = path.read_bytes()
    if not raw.startswith(b"TIMETAG") or len(raw) < _TAG_HEADER + 16:
        raise DatasetError(f"{path}: not an RTKLIB TIMETAG file")
    _, whole, frac = struct.unpack_from("<IId", raw, _TAG_HEADER)
    if not 0.0 <= frac < 1.0:
        raise DatasetError(f"{path}: the start time's fraction of a second is {frac!r}")
    rec = np.frombuffer(raw, "<u4", offset=_TAG_HEADER + 16).reshape(-1, 2)
    return whole + frac, rec[:, 0].astype(float), rec[:, 1].astype(float)


def _solution(path: Path) -> np.ndarray:
    """RTKLIB .pos rows: GPST (s since 1970, GPS scale), lat, lon (deg), height (m), vn, ve, vu (m/s)."""
    try:
        text = path.read_bytes().decode()
    except UnicodeDecodeError as e:
        raise DatasetError(f"{path}: not a text file (byte {e.start} is not UTF-8)") from None
    out = []
    for number, line in enumerate(text.splitlines(), 1):
        if line.startswith("%") or not line.strip():
            continue
        f = line.split()
        try:
            date, clock = f[0].split("/"), f[1].split(":")
            day = calendar.timegm((int(date[0]), int(date[1]), int(date[2]), int(clock[0]), int(clock[1]), 0))
            out.append([day + float(clock[2]), float(f[2]), float(f[3]), float(f[4]),
                        float(f[15]), float(f[16]), float(f[17])])
        except (ValueError, IndexError):
            raise DatasetError(f"{path}: cannot read solution line {line[:40]!r}") from None
        check_finite(np.array(out[-1:]), path, number)
    if len(out) < 2:
        raise DatasetError(f"{path}: fewer than two solution epochs")
    return np.array(out)
