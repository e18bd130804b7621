"""De-noising quality of EITF and the section 6.2 baselines, on a synthetic drive and on the real gyro.

    python benchmarks/denoise_quality.py [--seconds 180] [--seed 1] [--window 256 --hop 16 --guard 16]

Every method runs as on the live path: ``fusion.sliding`` windows, by default of 256 samples at 100 Hz,
hop 16, guard 16 (latency up to 0.31 s for each windowed method, 0 for ``none``). A larger guard moves
the output away from the window's edge: more latency, less edge lag.

(a) Simulated: firmware_sim's suburban drive through its IMU-440 error model; the clean signal is the
same unit's output without white noise, vibration and quantisation. Prints the RMSE to the clean
signal and the phase lag (cross-correlation peak against the clean signal, in ms, on top of the
window latency) for the z gyro and the x (forward) accelerometer.

(b) The real rtklibexplorer drive (gyro x, y, z in deg/s, 100 Hz; no truth): standard deviation at
standstill (stops found from the RTK speed), the change each method makes to the motion band below
2 Hz while driving (small is good: it should leave the motion alone), and how much of the band above
5 Hz (vibration) is left. Writes a figure like the paper's Fig. 7 to benchmarks/out/denoise_real_gyro.png.

Rows ``eitf (H of noise)`` fix the Hurst parameter to the one measured on a standstill instead of
each window's own (step 1 of the paper measures the window, motion included).
"""

from __future__ import annotations

import argparse
import datetime as dt
import struct
from pathlib import Path

import numpy as np
from scipy import signal

from firmware_sim.errors import IMU440, imu_output
from firmware_sim.trajectory import generate
from fusion.eitf import hurst
from fusion.sliding import GUARD, HOP, WINDOW, denoise_windows

RATE = 100.0  # Hz
# BSD-3 data, kept in the repository with its licence
DATA = Path(__file__).resolve().parents[1] / "tests" / "data" / "rtklibexplorer-drive0708"
OUT = Path(__file__).resolve().parent / "out"
METHODS = ("none", "wavelet", "emd-pr", "emd-st", "eitf")
COLOURS = {"none": "0.75", "wavelet": "tab:blue", "emd-pr": "tab:green", "emd-st": "tab:orange",
           "eitf": "tab:red", "eitf (H of noise)": "tab:purple"}


def simulated_drive(seconds: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(clean, noisy) arrays from firmware_sim's suburban drive, samples x (sensor z gyro rad/s, sensor x
    accel m/s^2). Noisy is the IMU-440 model's output; clean the same unit (same biases, scale factors,
    drift, temperature) without the white noise, the vibration and the quantisation that de-noising is
    meant to remove."""
    truth = generate("suburban")
    n = int(seconds * RATE)
    quiet = IMU440.replace(vibration=None, quantize=False, gyro={"random_walk": 0.0},
                           accel={"random_walk": 0.0})
    out = []
    for model in (quiet, IMU440):
        imu = imu_output(truth, model, seed)
        out.append(np.column_stack([imu.gyro[:n, 2], imu.accel[:n, 0]]))
    return out[0], out[1]


def lag_ms(out: np.ndarray, ref: np.ndarray, max_lag: int = 50) -> float:
    """Delay of ``out`` behind ``ref`` (ms) at the cross-correlation peak, refined by a parabola."""
    a = ref - ref.mean()
    b = out - out.mean()
    lags = np.arange(-max_lag, max_lag + 1)
    c = np.array([np.dot(a[max(0, -k) : a.shape[0] - max(0, k)], b[max(0, k) : b.shape[0] - max(0, -k)])
                  for k in lags])
    i = int(np.argmax(c))
    shift = 0.0
    if 0 < i < c.shape[0] - 1:
        den = c[i - 1] - 2 * c[i] + c[i + 1]
        shift = 0.5 * (c[i - 1] - c[i + 1]) / den if den else 0.0
    return float((lags[i] + shift) / RATE * 1e3)


def run_all(x: np.ndarray, h_noise: float, geometry: dict[str, int]) -> dict[str, np.ndarray]:
    out = {m: denoise_windows(x, m, **geometry) for m in METHODS}
    out["eitf (H of noise)"] = denoise_windows(x, "eitf", options={"h": h_noise}, **geometry)
    return out


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def part_a(seconds: float, seed: int, geometry: dict[str, int]) -> None:
    clean, noisy = simulated_drive(seconds, seed)
    still = slice(0, int(10 * RATE))
    h_noise = hurst(noisy[still, 0] - noisy[still, 0].mean())
    outs = run_all(noisy, h_noise, geometry)
    print(f"(a) firmware_sim suburban drive, first {seconds:.0f} s at {RATE:.0f} Hz, IMU-440 model (white "
          f"noise, road fGn H=0.9, engine harmonics, S1 quantisation); H at the first stop: {h_noise:.2f}")
    latency = (geometry["guard"] + geometry["hop"] - 1) / RATE
    print(f"    window {geometry['window']}, hop {geometry['hop']}, guard {geometry['guard']}: "
          f"latency <= {latency:.2f} s for every method but none")
    print(f"{'method':<20}{'gyro RMSE rad/s':>16}{'gyro lag ms':>12}{'acc RMSE m/s2':>15}{'acc lag ms':>12}")
    for name, y in outs.items():
        print(f"{name:<20}{rms(y[:, 0] - clean[:, 0]):16.4f}{lag_ms(y[:, 0], clean[:, 0]):12.1f}"
              f"{rms(y[:, 1] - clean[:, 1]):15.4f}{lag_ms(y[:, 1], clean[:, 1]):12.1f}")


def real_drive() -> tuple[np.ndarray, np.ndarray]:
    """(gyro samples x 3 in deg/s, speed in m/s at each IMU sample) of the rtklibexplorer drive.

    IMU time: the device ticks scaled onto the time-tag file's span, plus the logging delay of -0.125 s
    (see the data README); the RTK north/east velocity interpolated onto it.
    """
    raw = np.loadtxt(DATA / "imu_1934.csv", delimiter=",")[1:-1]
    tag = (DATA / "imu_1934.csv.tag").read_bytes()
    seconds, frac = struct.unpack_from("<Id", tag, 64)
    last_ms = struct.unpack_from("<I", tag, len(tag) - 8)[0]
    ticks = raw[:, 6] - raw[0, 6]
    t_imu = seconds + frac - 0.125 + ticks / ticks[-1] * last_ms / 1e3
    rows = [line.split() for line in (DATA / "gnss_1934_sf.pos").read_text().splitlines()
            if line and not line.startswith("%")]
    epoch = dt.datetime(1970, 1, 1)
    stamps = [dt.datetime.strptime(f"{r[0]} {r[1]}", "%Y/%m/%d %H:%M:%S.%f") for r in rows]
    t_gnss = np.array([(s - epoch).total_seconds() for s in stamps])
    speed = np.hypot([float(r[15]) for r in rows], [float(r[16]) for r in rows])
    return raw[:, 3:6], np.interp(t_imu, t_gnss, speed)


def band(x: np.ndarray, hz: float, kind: str) -> np.ndarray:
    sos = signal.butter(4, hz, btype=kind, fs=RATE, output="sos")
    return signal.sosfiltfilt(sos, x, axis=0)


def part_b(geometry: dict[str, int]) -> None:
    if not (DATA / "imu_1934.csv").exists():
        print(f"(b) skipped: the rtklibexplorer drive is not in {DATA}")
        return
    gyro, speed = real_drive()
    still = signal.medfilt((speed < 0.05).astype(float), 501) > 0.5  # stops of 5 s or more
    driving = speed > 2.0
    first_stop = np.flatnonzero(still)[:1024]
    h_noise = hurst(gyro[first_stop, 2] - gyro[first_stop, 2].mean())
    outs = run_all(gyro, h_noise, geometry)
    raw_slow = band(gyro, 2.0, "lowpass")
    raw_fast = band(gyro, 5.0, "highpass")
    w = geometry["window"]
    starts = [k for k in range(0, gyro.shape[0] - w, 500) if driving[k : k + w].all()]
    h_windows = np.median([hurst(gyro[k : k + w, 2]) for k in starts])
    print(f"\n(b) rtklibexplorer drive, gyro, {gyro.shape[0] / RATE:.0f} s; standstill {still.mean():.0%}, "
          f"driving > 2 m/s {driving.mean():.0%}; H of gyro z: {h_noise:.2f} at the first stop, "
          f"median {h_windows:.2f} over {len(starts)} windows while driving")
    print(f"{'method':<20}{'standstill std x/y/z deg/s':>28}{'motion <2 Hz changed z':>24}"
          f"{'vibration >5 Hz left z':>24}")
    for name, y in outs.items():
        std = np.std(y[still], axis=0)
        changed = rms((band(y, 2.0, "lowpass") - raw_slow)[driving, 2]) / rms(raw_slow[driving, 2])
        left = rms(band(y, 5.0, "highpass")[driving, 2]) / rms(raw_fast[driving, 2])
        print(f"{name:<20}{std[0]:10.3f}{std[1]:9.3f}{std[2]:9.3f}{changed:23.1%}{left:24.1%}")
    plot(gyro[:, 2], outs, driving, geometry)


def plot(yaw: np.ndarray, outs: dict[str, np.ndarray], driving: np.ndarray, geometry: dict[str, int]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(yaw.shape[0]) / RATE
    peaks = np.argsort(np.where(driving, np.abs(band(yaw, 0.5, "lowpass")), 0))[::-1]
    centres: list[int] = []
    for p in peaks:  # three turns at least 30 s apart, like Fig. 7 (b)-(d)
        if all(abs(p - c) > 30 * RATE for c in centres):
            centres.append(int(p))
        if len(centres) == 3:
            break
    fig, axes = plt.subplots(4, 1, figsize=(11, 13))
    spans = [slice(None)] + [slice(c - 400, c + 400) for c in sorted(centres)]
    for ax, span in zip(axes, spans, strict=True):
        for name, y in outs.items():
            ax.plot(t[span], y[span, 2], color=COLOURS[name], lw=0.6 if name == "none" else 1.0,
                    label="raw" if name == "none" else name)
        ax.set_ylabel("yaw rate (gyro z), deg/s")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=6, fontsize=8, loc="upper right")
    geo = "window {window} / hop {hop} / guard {guard}".format(**geometry)
    axes[0].set_title(f"rtklibexplorer drive: de-noised yaw rate (live, {geo})")
    axes[-1].set_xlabel("time since start of log, s")
    OUT.mkdir(exist_ok=True)
    fig.tight_layout()
    fig.savefig(OUT / "denoise_real_gyro.png", dpi=110)
    print(f"figure: {OUT / 'denoise_real_gyro.png'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=180.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--window", type=int, default=WINDOW)
    ap.add_argument("--hop", type=int, default=HOP)
    ap.add_argument("--guard", type=int, default=GUARD)
    a = ap.parse_args()
    geometry = {"window": a.window, "hop": a.hop, "guard": a.guard}
    part_a(a.seconds, a.seed, geometry)
    part_b(geometry)


if __name__ == "__main__":
    main()
