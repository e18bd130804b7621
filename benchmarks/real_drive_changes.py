"""What each change beyond the datasheet does on the real rtklibexplorer drive, switched on in turn.

    OPENBLAS_NUM_THREADS=1 python benchmarks/real_drive_changes.py [--methods kf,kf-nhc]

The drive (``tests/data/rtklibexplorer-drive0708``, BSD-3, imported as ``navhil import`` does) through
the README's three 45 s outages (120, 260, 400 s), each method under four settings, side by side:

- ``datasheet``: the IMU-440 datasheet's noise, the vehicle mount estimated during the drive (the
  constraints wait for 60 fixes above 5 m/s): what ``navhil evaluate`` does by default;
- ``+ noise``: the IMU noise identified at the drive's first standstill (``--imu-noise auto``);
- ``+ mount``: the mount a previous run saved (``[mount] state``, used from the first minute): here the
  estimate ``kf-nhc`` ends this same drive with, which is what the logger would have saved had it
  recorded it before; a previous run of another day would give a mount within its own estimate's error;
- ``+ both``.

Mean max / RMS horizontal error (m) over the outages.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fusion import outages  # noqa: E402
from fusion.navigator import Navigator  # noqa: E402
from tools.capture import evaluation  # noqa: E402

DRIVE = ROOT / "tests" / "data" / "rtklibexplorer-drive0708"
STARTS = [120.0, 260.0, 400.0]  # the README's outages of this drive
LENGTH = 45.0


def saved_mount(frames: list, config: object) -> tuple[float, float]:
    """The mount ``kf-nhc`` ends the drive with: what the logger saves for its next run."""
    nav = Navigator("kf-nhc", config)  # type: ignore[arg-type]
    for f in frames:
        nav.step(f)
    nav.finish()
    fit = nav.parts.corrector.mount_fit  # type: ignore[attr-defined]
    assert fit.angles is not None, "the drive gave no mount estimate"
    return float(fit.angles[0]), float(fit.angles[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", default="kf,kf-nhc")
    args = ap.parse_args()
    methods = args.methods.split(",")
    with tempfile.TemporaryDirectory(prefix="navhil-bench-") as tmp:
        capture = Path(tmp) / "rtklibexplorer.mcap"
        subprocess.run([sys.executable, "-m", "tools.cli", "import", "rtklibexplorer", str(DRIVE), "-o",
                        str(capture)], cwd=ROOT, check=True, capture_output=True)
        frames, truth, config = evaluation.load(capture)
    noise_config, found = evaluation.identified_noise(frames, config)
    mount = saved_mount(frames, config)
    variants = {
        "datasheet": config,
        "+ noise": noise_config,
        "+ mount": dataclasses.replace(config, vehicle_mount=mount),
        "+ both": dataclasses.replace(noise_config, vehicle_mount=mount),
    }
    print(f"rtklibexplorer drive 0708, outages at {', '.join(f'{s:g}' for s in STARTS)} s, {LENGTH:g} s each")
    print(f"identified noise: {found}")
    print(f"saved mount: pitch {math.degrees(mount[0]):.2f} deg, yaw {math.degrees(mount[1]):.2f} deg")
    print("| method | " + " | ".join(variants) + " |")
    print("|---|" + "---|" * len(variants))
    results = {name: outages.evaluate(frames, truth, STARTS, methods, LENGTH, cfg)["mean"]
               for name, cfg in variants.items()}
    for m in methods:
        cells = [f"{results[v][m]['max']:.1f} / {results[v][m]['rms']:.1f}" for v in variants]
        print(f"| {m} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
