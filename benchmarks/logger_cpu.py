"""CPU of ``navhil log`` at the rig's nominal rates, and how well it stamps, against a bare reader.

Three paced writer processes (``hil.vserial``) stream a simulated drive's real device bytes over ptys:
IMU-440 S1 at 100 Hz (115200 baud), Superstar II #20 at 1 Hz (19200), KVH HDM at 10 Hz (4800), from
46 s into the drive so that the GPS has a fix and the fusion runs. Side by side, one after the other:

- ``bare``: the floor. A process with one ``TimedReader`` thread per port that only reads (and decodes
  the IMU for its stamps): what reading the ports costs at all. ``bare-settled`` reads the same way with
  settled reads, as the logger does without ``--can-out`` and ``--live`` (a message in one or two reads).
- ``log``: ``navhil log --method none`` (raw + decoded channels, flushed every second).
- ``kf`` (or any other fusion method's name): ``navhil log --method kf`` (live fusion, /nav/* at 20 Hz).

A round runs its variants at the same time, each on ports of its own with the same schedule, so the
machine's other load (it is shared) weighs on them alike; by default ``bare`` beside ``log``, then
``bare`` beside ``kf``.

CPU = process time (user + system, all threads) / wall time over the streaming window, as a share of
one core; the goal is under 10 %, and the logger with ``kf`` at most 1.3x the best bare reader (``x bare``
and ``x settled``: against ``bare`` and ``bare-settled`` of the same round). ``--threads`` adds
each thread's share (the main thread first, then the others in the order started: for a bare reader
IMU-440, Superstar II, KVH; for this tree's logger the one thread that reads every port, then the
three that set the devices up and wait meanwhile). Stamp error = an IMU frame's ``t`` minus when its
first byte was scheduled onto the line (includes the writer's lateness); p50 / p99 / max in ms. If the
GIL hurt the logger's readers (a reader waiting for the decoding thread), its p99 would stand out from
the bare reader's.

    .venv/bin/python benchmarks/logger_cpu.py [--seconds 20] [--rounds bare+log,bare+kf]
    .venv/bin/python benchmarks/logger_cpu.py --rounds bare+kf+kf@../main   # this tree's kf beside another's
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
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from drivers import imu440, ports, registry  # noqa: E402
from firmware_sim.segments import scenario_from_dict  # noqa: E402
from firmware_sim.streams import Drive, drive  # noqa: E402
from hil.vserial import PtyPair, open_paths, start_paced_writer  # noqa: E402
from tools.capture.reader import Capture  # noqa: E402

FLAGS = {"imu440": "--imu", "superstar2": "--gps", "kvh": "--compass"}
START = 46.0  # s into the drive: past the GPS's time to first fix (firmware_sim.gps_model, 45 s)
TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system time of every thread of ``pid`` (s)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def thread_seconds(pid: int) -> dict[int, float]:
    """User + system time of each thread of ``pid`` (s), by thread id (ids grow in the order the
    threads were started: the main thread's is ``pid``)."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the thread ended between the listing and the read
            continue
        out[int(task.name)] = (int(fields[11]) + int(fields[12])) / TICK
    return out


def thread_switches(pid: int) -> dict[int, int]:
    """Context switches (voluntary + involuntary: about the wake-ups) of each thread of ``pid``."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            text = (task / "status").read_text()
        except OSError:
            continue
        out[int(task.name)] = sum(int(line.split()[1]) for line in text.splitlines()
                                  if "ctxt_switches:" in line)
    return out


def bare_read(paths: dict[str, str], stop: Any, stamps_out: str, settle: bool = False) -> None:
    """The floor: one reader thread per port, reads thrown away; IMU stamps as (seq, t) to a file.
    ``settle``: settled reads, as the logger reads without CAN output (``drivers.ports.TimedReader``)."""
    imu: list[tuple[int, float]] = []

    def read(name: str, path: str) -> None:
        baud = registry.get(name).baud
        reader = ports.TimedReader(ports.open_serial(path, baud), baud, settle=settle)
        dec = imu440.Decoder(baud) if name == "imu440" else None
        while not stop.is_set():
            data, t = reader.read()
            if dec is not None and data:
                imu.extend((f.seq, f.t) for f in dec.feed(data, t) if f.kind == "S1")

    threads = [threading.Thread(target=read, args=item, daemon=True) for item in paths.items()]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    np.save(stamps_out, np.array(imu, dtype=float).reshape(-1, 2))


def wait_open(pid: int, paths: list[str], timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
            raise RuntimeError(f"process {pid} ended before it opened its ports")
        if set(paths) <= open_paths(pid):
            return
        time.sleep(0.05)
    raise RuntimeError(f"process {pid} did not open {paths}")


def stream_window(d: Drive, seconds: float) -> dict[str, tuple[list[float], list[bytes]]]:
    out = {}
    for name in FLAGS:
        sel = [(t - START, b) for t, b in d.streams[name] if START <= t < START + seconds]
        out[name] = ([t for t, _ in sel], [b for _, b in sel])
    return out


class Variant:
    """One reader (``bare``) or logger (``log``: no fusion; else the method's name) process on ports of
    its own; ``KIND@DIR`` runs that logger from another checkout (DIR), to set two versions side by side."""

    def __init__(self, kind: str, tmp: Path, run: int, profile: Path | None = None) -> None:
        self.kind = kind
        self.ptys = {name: PtyPair() for name in FLAGS}
        paths = {name: p.path for name, p in self.ptys.items()}
        file = f"{run}-{kind}".replace("/", "_")
        self.stamps_file = tmp / f"{file}.npy"
        self.out = tmp / f"{file}.mcap"
        kind, _, tree = kind.partition("@")
        root = Path(tree).resolve() if tree else ROOT
        if kind in ("bare", "bare-settled"):
            ctx = mp.get_context("fork")
            self.stop = ctx.Event()
            # a daemon: a reader that fails must not leave its process holding the ports' locks
            self.proc = ctx.Process(target=bare_read, args=(paths, self.stop, str(self.stamps_file),
                                                            kind == "bare-settled"), daemon=True)
            self.proc.start()
        else:
            method = "none" if kind == "log" else kind
            args = [a for name, p in paths.items() for a in (FLAGS[name], p)]
            prof = [] if profile is None else ["-m", "cProfile", "-o", str(profile / f"{file}.prof")]
            cmd = [sys.executable, *prof, "-m", "tools.cli", "log", *args, "-o", str(self.out),
                   "--method", method, "--no-setup", "--quiet"]
            env = {**os.environ, "PYTHONPATH": str(root)}
            self.proc = subprocess.Popen(cmd, cwd=root, stderr=subprocess.PIPE, text=True, env=env)
        self.pid = self.proc.pid
        self.paths = list(paths.values())

    def stream(self, streams: dict, t0: float) -> list:
        return [start_paced_writer(self.ptys[n].master, times, chunks, registry.get(n).baud, t0)
                for n, (times, chunks) in streams.items()]

    def finish(self) -> tuple[np.ndarray, int, dict[str, int]]:
        """(seq, t) of the IMU frames it stamped, the solutions it logged and its reads per port (a
        logger's: its raw channels' messages)."""
        try:
            if self.kind.startswith("bare"):
                self.stop.set()
                self.proc.join(15)
                if self.proc.is_alive():
                    self.proc.kill()
                    raise RuntimeError(f"the {self.kind} reader did not end")
                return np.load(self.stamps_file), 0, {}
            self.proc.send_signal(signal.SIGINT)
            _, err = self.proc.communicate(timeout=30)
            if self.proc.returncode != 0:
                raise RuntimeError(f"navhil log failed: {err}")
            with Capture(self.out) as c:
                seq_t = np.array([(m.seq, c.t(m.timestamp.seconds * 10**9 + m.timestamp.nanos))
                                  for _, m in c.decoded("/imu")], dtype=float).reshape(-1, 2)
                topics = c.topics()
                reads = {n: topics.get(f"/{n}/raw", ("", 0))[1] for n in FLAGS}
                return seq_t, topics.get("/nav/fix", ("", 0))[1], reads
        finally:
            for p in self.ptys.values():
                p.close()


def run_round(kinds: list[str], d: Drive, seconds: float, tmp: Path, run: int,
              profile: Path | None = None) -> dict[str, dict[str, Any]]:
    """The variants at the same time, on the same schedule: whatever else loads the machine loads
    them alike. ``profile``: the loggers' main threads under cProfile, a file each there."""
    streams = stream_window(d, seconds)
    variants = [Variant(k, tmp, run, profile) for k in kinds]
    for v in variants:
        wait_open(v.pid, v.paths)
    time.sleep(0.5)
    t0 = time.monotonic() + 0.2
    writers = [w for v in variants for w in v.stream(streams, t0)]
    time.sleep(max(0.0, t0 - time.monotonic()))
    c0, w0 = [cpu_seconds(v.pid) for v in variants], time.monotonic()
    th0 = [thread_seconds(v.pid) for v in variants]
    sw0 = [thread_switches(v.pid) for v in variants]
    time.sleep(seconds)
    c1, w1 = [cpu_seconds(v.pid) for v in variants], time.monotonic()
    th1 = [thread_seconds(v.pid) for v in variants]
    sw1 = [thread_switches(v.pid) for v in variants]
    for w in writers:
        w.join(5)
    time.sleep(0.5)
    out = {}
    for v, a, b, ta, tb, sa, sb in zip(variants, c0, c1, th0, th1, sw0, sw1, strict=True):
        seq_t, solutions, reads = v.finish()
        # the drive's S1 counter is the sample index; its first byte was scheduled at t0 + (t_k - START)
        sched = t0 + d.imu.t[seq_t[:, 0].astype(int)] - START
        err_ms = (seq_t[:, 1] - sched) * 1e3
        out[v.kind] = {"cpu": (b - a) / (w1 - w0), "frames": len(seq_t),
                       "p50": float(np.percentile(err_ms, 50)), "p99": float(np.percentile(err_ms, 99)),
                       "max": float(err_ms.max()), "solutions": solutions,
                       "threads": [(tb[k] - ta.get(k, 0.0)) / (w1 - w0) for k in sorted(tb)],
                       "switches": [(sb[k] - sa.get(k, 0)) / (w1 - w0) for k in sorted(sb)],
                       "reads": {n: r / seconds for n, r in reads.items()}}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="streaming window per round (s)")
    ap.add_argument("--rounds", default="bare+log,bare+kf",
                    help="comma-separated rounds; in a round, variants joined by + run at the same time")
    ap.add_argument("--threads", action="store_true",
                    help="also each thread's CPU (%% of a core, main thread first, then in the order "
                    "started), its context switches a second (about its wake-ups) and a logger's reads a "
                    "second per port (its raw channels over the window)")
    ap.add_argument("--profile", metavar="DIR", type=Path,
                    help="run the loggers' main threads under cProfile: ROUND-VARIANT.prof in DIR")
    args = ap.parse_args()
    scenario = scenario_from_dict({
        "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
        "segments": [{"kind": "standstill", "duration": 20}, {"kind": "accelerate", "speed": 12.0},
                     {"kind": "cruise", "duration": START + args.seconds}]})
    d = drive(scenario, seed=11)
    load = os.getloadavg()[0]
    print(f"nominal rates over ptys for {args.seconds:g} s per round (load average {load:.1f}, "
          f"{os.cpu_count()} cores)")
    print(f"{'round':6} {'variant':18} {'CPU % of a core':>16} {'x bare':>7} {'x settled':>9} "
          f"{'IMU frames':>10} {'stamp p50 ms':>12} {'p99 ms':>7} {'max ms':>7} {'/nav/fix':>8}")
    with tempfile.TemporaryDirectory() as tmp:
        for run, spec in enumerate(args.rounds.split(",")):
            if args.profile is not None:
                args.profile.mkdir(parents=True, exist_ok=True)
            results = run_round(spec.split("+"), d, args.seconds, Path(tmp), run, args.profile)
            def ratio(r: dict, base: dict | None) -> str:
                return f"{r['cpu'] / base['cpu']:.2f}" if base and base["cpu"] > 0 else "-"

            for kind, r in results.items():
                print(f"{run:<6d} {kind:18} {100 * r['cpu']:16.1f} {ratio(r, results.get('bare')):>7} "
                      f"{ratio(r, results.get('bare-settled')):>9} {r['frames']:10d} "
                      f"{r['p50']:12.3f} {r['p99']:7.3f} {r['max']:7.2f} {r['solutions']:8d}", flush=True)
                if args.threads:
                    print(f"{'':6} {'  threads':18} " + " ".join(f"{100 * c:.1f}" for c in r["threads"]))
                    print(f"{'':6} {'  switches/s':18} " + " ".join(f"{c:.0f}" for c in r["switches"]))
                    if r["reads"]:
                        print(f"{'':6} {'  reads/s':18} "
                              + " ".join(f"{n} {c:.0f}" for n, c in r["reads"].items()))
            print(f"       (load average {os.getloadavg()[0]:.1f} after the round)", flush=True)


if __name__ == "__main__":
    main()
