"""EMD time per window against the ``emd`` package and PyEMD on the same windows, and EITF throughput.

    python benchmarks/emd_speed.py [--windows 40] [--runs 3] [--baseline REV]

Windows are consecutive stretches of the real rtklibexplorer drive's gyro (x, y, z, deg/s, 100 Hz);
without that file, a synthetic gyro-like signal. Each library decomposes the same windows with its own
default settings; the table gives milliseconds per window (best of ``--runs`` passes over all windows),
the ratios (reference time / ours), and on how many windows the IMF counts agree exactly and within
one (on noise, PyEMD's rule of sifting on until at most two extrema are left usually adds an IMF or two).
Beside ours, the EMD kernel of git revision ``--baseline`` (default: the last one before the kernel's
work arrays, find_extrema and splines were reworked; '' for none), timed on the same windows in turn,
and whether its IMFs are the same to the bit; the speed-up is ours against it both called as kernels
(without ``fusion.emd.emd``'s input checks, which the references' ratios keep).
Then the live path: the six-channel ``SlidingDenoiser`` (EITF, default geometry) fed the drive in 0.1 s
blocks, in samples per second (one sample = all six channels) and as a multiple of real time at 100 Hz,
beside the rate the EMD of its windows alone would allow (the rest is Hurst fit, thresholds, shrinking
and the window bookkeeping; before they were compiled into one call per window, 37-82x real time).
Last, the cold start: the first call in a fresh process with an empty numba cache (compile) and with
the cache filled.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
from _cold_start import first_call  # benchmarks/ beside this script

from fusion import emd as emd_module
from fusion.emd import emd
from fusion.sliding import SlidingDenoiser

# BSD-3 data, kept in the repository with its licence
DRIVE = Path(__file__).resolve().parents[1] / "tests" / "data" / "rtklibexplorer-drive0708" / "imu_1934.csv"
SIZES = (128, 256, 512, 1024)
RATE = 100.0  # Hz
BASELINE = "f844ae0"  # the EMD kernel before this benchmark's last speed-up


def drive_imu() -> np.ndarray:
    """samples x (accel x y z in g, gyro x y z in deg/s) of the real drive, or a synthetic stand-in."""
    if DRIVE.exists():
        return np.loadtxt(DRIVE, delimiter=",")[1:-1, :6]  # first and last lines may be partial
    rng = np.random.default_rng(0)
    t = np.arange(54858) / RATE
    motion = np.column_stack([np.sin(2 * np.pi * f * t) for f in (0.05, 0.11, 0.07, 0.2, 0.13, 0.09)])
    return motion * 5 + rng.standard_normal(motion.shape)


def windows(gyro: np.ndarray, size: int, count: int) -> list[np.ndarray]:
    out = []
    for start in np.linspace(0, gyro.shape[0] - size, count // 3 + 1).astype(int):
        out.extend(np.ascontiguousarray(gyro[start : start + size, axis]) for axis in range(3))
    return out[:count]


def best_time(fn: Callable[[np.ndarray], np.ndarray], data: list[np.ndarray], runs: int) -> float:
    best = np.inf
    for _ in range(runs):
        t = time.perf_counter()
        for w in data:
            fn(w)
        best = min(best, time.perf_counter() - t)
    return best / len(data)


def interleaved_times(fn: Callable[[np.ndarray], np.ndarray], other: Callable[[np.ndarray], np.ndarray],
                      data: list[np.ndarray], runs: int) -> tuple[float, float]:
    """``best_time`` of both, their passes taken in turn, so that a busy machine slows both alike."""
    times = [(best_time(fn, data, 1), best_time(other, data, 1)) for _ in range(runs)]
    return min(t[0] for t in times), min(t[1] for t in times)


def references() -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    refs: dict[str, Callable[[np.ndarray], np.ndarray]] = {}
    try:
        import emd as emd_pkg

        refs["emd"] = lambda w: emd_pkg.sift.sift(w).T
    except ImportError:
        print("emd package not installed: no comparison")
    try:
        from PyEMD import EMD

        refs["PyEMD"] = EMD().emd
    except ImportError:
        print("PyEMD (EMD-signal) not installed: no comparison")
    return refs


def kernel_emd(kernels) -> Callable[[np.ndarray], np.ndarray]:
    """``kernels.emd`` with ``fusion.emd``'s settings, called directly: ours and the baseline both timed
    without ``fusion.emd.emd``'s input checks (a few microseconds a call, a tenth of a 256-sample EMD)."""
    settings = (emd_module.SD_THRESH, emd_module.MAX_ITERS, emd_module.ENERGY_THRESH, emd_module.SIFT_THRESH,
                emd_module.MIRRORED)
    return lambda w: kernels.emd(w, 0, *settings)


def baseline_emd(rev: str) -> Callable[[np.ndarray], np.ndarray] | None:
    """``emd`` with ``fusion/_emd_kernels.py`` as it was at git revision ``rev``, or None if git cannot
    show it. The file is compiled from a folder of its own (numba caches it there, per revision)."""
    repo = Path(__file__).resolve().parents[1]
    shown = subprocess.run(["git", "-C", str(repo), "show", f"{rev}:fusion/_emd_kernels.py"],
                           capture_output=True, text=True)
    if shown.returncode != 0:
        print(f"baseline {rev} not available: {shown.stderr.strip()}")
        return None
    folder = Path(tempfile.gettempdir()) / f"navhil-emd-baseline-{rev}"
    folder.mkdir(exist_ok=True)
    path = folder / "emd_kernels_baseline.py"
    if not path.exists() or path.read_text() != shown.stdout:
        path.write_text(shown.stdout)
    spec = importlib.util.spec_from_file_location("emd_kernels_baseline", path)
    kernels = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = kernels  # numba's cache finds the module by name
    spec.loader.exec_module(kernels)
    return kernel_emd(kernels)


def cold_start() -> tuple[float, float]:
    """Seconds for the first EITF call in a new process: empty numba cache, then the filled one."""
    code = (
        "import time, numpy as np; t = time.perf_counter(); from fusion.eitf import eitf; "
        "eitf(np.sin(np.arange(256) * 0.3)); print(time.perf_counter() - t)"
    )
    return first_call(code)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--windows", type=int, default=40)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline", default=BASELINE, help="git revision of the EMD kernel to time beside ours")
    a = ap.parse_args()
    warnings.simplefilter("ignore")  # emd 0.8.1 warns from inside its own energy test
    imu = drive_imu()
    source = "rtklibexplorer drive gyro" if DRIVE.exists() else "synthetic gyro"
    refs = references()
    base = baseline_emd(a.baseline) if a.baseline else None
    ours = kernel_emd(emd_module._emd_kernels)
    emd(imu[:256, 3].copy())  # compile (or load the cache) outside the timing
    if base is not None:
        base(imu[:256, 3].copy())
    print(f"EMD per window, {a.windows} windows of the {source}, best of {a.runs}")
    head = f"{'W':>5} {'ours ms':>8}"
    if base is not None:
        head += f" {a.baseline + ' ms':>12} {'speed-up':>8} {'same bits':>10}"
    for name in refs:
        head += f" {name + ' ms':>9} {'ratio':>7} {'IMF count same / +-1':>21}"
    print(head)
    for size in SIZES:
        data = windows(imu[:, 3:6], size, a.windows)
        mine = best_time(emd, data, a.runs)
        counts = [emd(w).shape[0] for w in data]
        line = f"{size:>5} {mine * 1e3:8.3f}"
        if base is not None:
            kernel, old = interleaved_times(ours, base, data, a.runs)  # both as kernel calls
            same = sum(np.array_equal(ours(w), base(w)) for w in data)
            line = f"{size:>5} {mine * 1e3:8.3f} {old * 1e3:12.3f} {old / kernel:7.2f}x"
            line += f" {same:>3} of {len(data):<3}"
        for fn in refs.values():
            t = best_time(fn, data, max(1, a.runs - 1))
            diff = np.abs(np.array(counts) - [fn(w).shape[0] for w in data])
            agree = f"{np.sum(diff == 0)} / {np.sum(diff <= 1)} of {len(data)}"
            line += f" {t * 1e3:9.3f} {t / mine:6.1f}x {agree:>21}"
        print(line)

    seconds = min(120.0, imu.shape[0] / RATE)
    block = int(0.1 * RATE)
    live = imu[: int(seconds * RATE)]
    stream = SlidingDenoiser(channels=6)
    t = time.perf_counter()
    for k in range(0, live.shape[0], block):
        stream.push(live[k : k + block])
    stream.flush()
    elapsed = time.perf_counter() - t
    rate = live.shape[0] / elapsed
    print(f"\nEITF live path, 6 channels, window {stream.window}, hop {stream.hop}, guard {stream.guard} "
          f"(latency <= {stream.latency} samples = {stream.latency / RATE:.2f} s at {RATE:.0f} Hz):")
    print(f"  {rate:,.0f} samples/s over {seconds:.0f} s of the {source} = {rate / RATE:.0f}x real time")
    starts = range(0, live.shape[0] - stream.window + 1, stream.hop)
    cols = [np.ascontiguousarray(live[k : k + stream.window, c]) for k in starts for c in range(6)]
    t = time.perf_counter()
    for w in cols:
        ours(w)
    emd_rate = len(starts) * stream.hop / (time.perf_counter() - t)
    print(f"  the EMD of the same windows alone: {emd_rate:,.0f} samples/s = {emd_rate / RATE:.0f}x real time"
          f" (EMD {rate / emd_rate:.0%} of the live path's time)")
    if base is not None:
        t = time.perf_counter()
        for w in cols:
            base(w)
        base_rate = len(starts) * stream.hop / (time.perf_counter() - t)
        then = 1 / (1 / rate - 1 / emd_rate + 1 / base_rate)  # the live path's other work, then that EMD
        print(f"  the EMD of {a.baseline} on them: {base_rate:,.0f} samples/s = {base_rate / RATE:.0f}x real"
              f" time (the live path with it: about {then / RATE:.0f}x, estimated)")

    cold, warm = cold_start()
    print(f"\nfirst EITF call in a new process: {cold:.1f} s with an empty numba cache, {warm:.2f} s cached")


if __name__ == "__main__":
    main()
