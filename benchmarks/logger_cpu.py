"""CPU of ``navhil log`` at the rig's nominal rates, and how well it stamps, against a bare reader.

Three paced writer processes (``hil.vserial``) stream a simulated drive's real device bytes over ptys:
IMU-440 S1 at 100 Hz (115200 baud), Superstar II #20 at 1 Hz (19200), KVH HDM at 10 Hz (4800), from
46 s into the drive so that the GPS has a fix and the fusion runs. Side by side, one after the other:

- ``bare``: the floor. A process with one ``TimedReader`` thread per port that only reads (and decodes
  the IMU for its stamps): what reading the ports costs at all.
- ``log``: ``navhil log --method none`` (raw + decoded channels, flushed every second).
- ``log+kf``: ``navhil log --method kf`` (live fusion, /nav/* at 20 Hz).

CPU = process time (user + system, all threads) / wall time over the streaming window, as a share of
one core; the goal is under 10 %. Stamp error = an IMU frame's ``t`` minus when its first byte was
scheduled onto the line (includes the writer's lateness); p50 / p99 / max in ms. If the GIL hurt the
logger's reader threads (a reader waiting for the decoding thread), its p99 would stand out from the
bare reader's.

    .venv/bin/python benchmarks/logger_cpu.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from drivers import imu440, ports, registry  # noqa: E402
from firmware_sim.segments import scenario_from_dict  # noqa: E402
from firmware_sim.streams import drive  # noqa: E402
from hil.vserial import PtyPair, start_paced_writer  # noqa: E402
from tools.capture import Capture  # noqa: E402

FLAGS = {"imu440": "--imu", "superstar2": "--gps", "kvh": "--compass"}
START = 46.0  # s into the drive: past the GPS's time to first fix (firmware_sim.gps_model, 45 s)
TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system time of every thread of ``pid`` (s)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def bare_read(paths: dict[str, str], seconds: float, stamps_out: str) -> None:
    """The floor: one reader thread per port, reads thrown away; IMU stamps as (seq, t) to a file."""
    stop = time.monotonic() + seconds
    imu: list[tuple[int, float]] = []

    def read(name: str, path: str) -> None:
        baud = registry.get(name).baud
        reader = ports.TimedReader(ports.open_serial(path, baud), baud)
        dec = imu440.Decoder(baud) if name == "imu440" else None
        for data, t in reader.chunks(until=stop):
            if dec is not None:
                imu.extend((f.seq, f.t) for f in dec.feed(data, t) if f.kind == "S1")

    threads = [threading.Thread(target=read, args=item) for item in paths.items()]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    np.save(stamps_out, np.array(imu, dtype=float).reshape(-1, 2))


def wait_open(pid: int, paths: list[str], timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        held = set()
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                held.add(os.readlink(fd))
            except OSError:
                continue
        if set(paths) <= held:
            return
        time.sleep(0.05)
    raise RuntimeError(f"process {pid} did not open {paths}")


def stream_window(d, seconds: float) -> dict[str, tuple[list[float], list[bytes]]]:
    out = {}
    for name in FLAGS:
        sel = [(t - START, b) for t, b in d.streams[name] if START <= t < START + seconds]
        out[name] = ([t for t, _ in sel], [b for _, b in sel])
    return out


def run_variant(kind: str, d, seconds: float, tmp: Path) -> dict[str, float]:
    streams = stream_window(d, seconds)
    ptys = {name: PtyPair() for name in FLAGS}
    paths = {name: p.path for name, p in ptys.items()}
    stamps_file = tmp / f"{kind}.npy"
    out = tmp / f"{kind}.mcap"
    try:
        if kind == "bare":
            proc = mp.get_context("fork").Process(target=bare_read,
                                                  args=(paths, seconds + 2.0, str(stamps_file)))
            proc.start()
            pid = proc.pid
        else:
            method = "kf" if kind == "log+kf" else "none"
            args = [a for name, p in paths.items() for a in (FLAGS[name], p)]
            proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "log", *args, "-o", str(out),
                                     "--method", method, "--no-setup", "--quiet"], cwd=ROOT,
                                    stderr=subprocess.PIPE, text=True)
            pid = proc.pid
        wait_open(pid, list(paths.values()))
        time.sleep(0.5)
        t0 = time.monotonic() + 0.2
        writers = [start_paced_writer(ptys[n].master, times, chunks, registry.get(n).baud, t0)
                   for n, (times, chunks) in streams.items()]
        time.sleep(max(0.0, t0 - time.monotonic()))
        c0, w0 = cpu_seconds(pid), time.monotonic()
        time.sleep(seconds)
        c1, w1 = cpu_seconds(pid), time.monotonic()
        for w in writers:
            w.join(5)
        if kind == "bare":
            proc.join(10)
            seq_t = np.load(stamps_file)
            solutions = 0
        else:
            time.sleep(0.5)
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=30)
            if proc.returncode != 0:
                raise RuntimeError(f"navhil log failed: {err}")
            with Capture(out) as c:
                seq_t = np.array([(m.seq, c.t(m.timestamp.seconds * 10**9 + m.timestamp.nanos))
                                  for _, m in c.decoded("/imu")], dtype=float).reshape(-1, 2)
                solutions = c.topics().get("/nav/fix", ("", 0))[1]
    finally:
        for p in ptys.values():
            p.close()
    # the drive's S1 counter is the sample index; its first byte was scheduled at t0 + (t_k - START)
    sample_t = d.imu.t
    sched = t0 + sample_t[seq_t[:, 0].astype(int)] - START
    err_ms = (seq_t[:, 1] - sched) * 1e3
    return {"cpu": (c1 - c0) / (w1 - w0), "frames": len(seq_t), "p50": float(np.percentile(err_ms, 50)),
            "p99": float(np.percentile(err_ms, 99)), "max": float(err_ms.max()), "solutions": solutions}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="streaming window per variant (s)")
    ap.add_argument("--variants", default="bare,log,log+kf")
    args = ap.parse_args()
    scenario = scenario_from_dict({
        "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
        "segments": [{"kind": "standstill", "duration": 20}, {"kind": "accelerate", "speed": 12.0},
                     {"kind": "cruise", "duration": START + args.seconds}]})
    d = drive(scenario, seed=11)
    load = os.getloadavg()[0]
    print(f"nominal rates over ptys for {args.seconds:g} s per variant (load average {load:.1f}, "
          f"{os.cpu_count()} cores)")
    print(f"{'variant':8} {'CPU % of a core':>16} {'x bare':>7} {'IMU frames':>10} "
          f"{'stamp p50 ms':>12} {'p99 ms':>7} {'max ms':>7} {'/nav/fix':>8}")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for kind in args.variants.split(","):
            r = results[kind] = run_variant(kind, d, args.seconds, Path(tmp))
            base = results.get("bare")
            ratio = f"{r['cpu'] / base['cpu']:.1f}" if base and base["cpu"] > 0 else "-"
            print(f"{kind:8} {100 * r['cpu']:16.1f} {ratio:>7} {r['frames']:10d} {r['p50']:12.3f} "
                  f"{r['p99']:7.3f} {r['max']:7.2f} {r['solutions']:8d}", flush=True)


if __name__ == "__main__":
    main()
