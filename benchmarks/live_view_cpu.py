"""CPU of ``navhil log`` serving the live view to one client, against the same logger without a view, and
the view's delay.

As ``benchmarks/logger_cpu.py``: paced writer processes stream a simulated drive's real device bytes over
ptys at the rig's nominal rates (IMU-440 S1 at 100 Hz, Superstar II #20 at 1 Hz, KVH HDM at 10 Hz), from
46 s into the drive so that the GPS has a fix and the fusion runs. Side by side, at the same time and on
the same schedule (so the shared machine's other load weighs on both alike):

- ``kf``: ``navhil log --method kf`` (live fusion, /nav/* at 20 Hz), no view;
- ``kf+view``: the same with ``--live 127.0.0.1:PORT`` and one Foxglove WebSocket client (in this
  process, ``tests/live_client.py``) subscribed to every channel the view offers;
- ``kf+idle``: the view served, no client connected;
- ``kf+none``: one client connected that subscribes to nothing;
- ``KIND@DIR``: that variant run from another checkout (DIR), to set two versions side by side.

``--variants`` picks them (default ``kf,kf+view``). ``--threads`` adds each thread's share of a core,
in the order the threads were started (the main thread first), with its kernel name: the SDK's
threads are named by its runtime (``tokio-*``), Python's threads all by the interpreter. ``--profile
DIR`` runs each logger under cProfile (its main thread: the loop, decoding, writing, fusion, the tap)
into ``DIR/ROUND-VARIANT.prof``; its CPU figures then include the profiler's.

CPU = process time (user + system, all threads) / wall time over the streaming window, as a share of one
core. Delay = an IMU message's arrival at the client minus its log time (the arrival of the packet's first
byte at the logger): it bounds the delay from the decoded frame to the client from above by the packet's
line time (about 3 ms at 115200 baud). p50 / p99 / max in ms.

    .venv/bin/python benchmarks/live_view_cpu.py [--seconds 20] [--rounds 2] [--threads]
    .venv/bin/python benchmarks/live_view_cpu.py --variants kf,kf+view,kf+view@../main
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.logger_cpu import FLAGS, START, cpu_seconds, stream_window, thread_seconds, wait_open  # noqa: E402
from drivers import registry  # noqa: E402
from firmware_sim.segments import scenario_from_dict  # noqa: E402
from firmware_sim.streams import Drive, drive  # noqa: E402
from hil.vserial import PtyPair, start_paced_writer  # noqa: E402
from tests.live_client import Client  # noqa: E402
from tools.capture.reader import Capture  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Watcher(threading.Thread):
    """One client of the view: subscribes to every channel offered and keeps, per IMU message, its delay
    (ns) and the last /status."""

    def __init__(self, port: int, subscribe: bool = True) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.subscribe = subscribe
        self.stop = threading.Event()
        self.delays: list[int] = []
        self.received = 0
        self.status: dict | None = None
        self.error: str | None = None

    def run(self) -> None:
        try:
            with Client(self.port) as c:
                c.wait_for_topics(["/imu", "/status"], 60)
                decode_status = c.decoder("/status")
                subscribed: set[str] = set()
                while not self.stop.is_set():
                    # a channel is offered at its first message
                    if self.subscribe and (new := sorted(set(c.channels) - subscribed)):
                        c.subscribe(new)
                        subscribed.update(new)
                    m = c.recv(0.2)
                    if m is None:
                        continue
                    self.received += 1
                    if m.topic == "/imu":
                        self.delays.append(m.t_recv_ns - m.log_time_ns)
                    elif m.topic == "/status":
                        self.status = decode_status(m.data)
        except Exception as e:  # reported in the table, not a traceback in another thread
            self.error = f"{type(e).__name__}: {e}"


VARIANTS = ("kf", "kf+view", "kf+idle", "kf+none")


class Logger:
    """``navhil log --method kf`` on ports of its own: without the view (``kf``), with it and a client
    subscribed to everything (``kf+view``), with no client (``kf+idle``), with a client subscribed to
    nothing (``kf+none``); ``KIND@DIR`` runs it from the checkout DIR."""

    def __init__(self, kind: str, tmp: Path, run: int, profile: Path | None = None) -> None:
        self.kind = kind
        base, _, where = kind.partition("@")
        if base not in VARIANTS:
            raise SystemExit(f"unknown variant {kind!r}: one of {', '.join(VARIANTS)}, optionally @DIR")
        root = Path(where).resolve() if where else ROOT
        self.ptys = {name: PtyPair() for name in FLAGS}
        self.out = tmp / f"{run}-{kind.replace('/', '_')}.mcap"
        args = [a for name, p in self.ptys.items() for a in (FLAGS[name], p.path)]
        self.port = free_port() if base != "kf" else None
        live = ["--live", f"127.0.0.1:{self.port}"] if self.port else []
        prof = ([] if profile is None else
                ["-m", "cProfile", "-o", str(profile / f"{run}-{kind.replace('/', '_')}.prof")])
        cmd = [sys.executable, *prof, "-m", "tools.cli", "log", *args, "-o", str(self.out), "--method", "kf",
               "--no-setup", "--quiet", *live]
        env = {**os.environ, "PYTHONPATH": str(root)}
        self.proc = subprocess.Popen(cmd, cwd=root, stderr=subprocess.PIPE, text=True, env=env)
        self.watcher = (Watcher(self.port, subscribe=base == "kf+view")
                        if base in ("kf+view", "kf+none") else None)

    def stream(self, streams: dict, t0: float) -> list:
        return [start_paced_writer(self.ptys[n].master, times, chunks, registry.get(n).baud, t0)
                for n, (times, chunks) in streams.items()]

    def finish(self) -> dict:
        try:
            if self.watcher is not None:
                self.watcher.stop.set()
                self.watcher.join(10)
            self.proc.send_signal(signal.SIGINT)
            _, err = self.proc.communicate(timeout=60)
            if self.proc.returncode != 0:
                raise RuntimeError(f"navhil log failed: {err}")
            with Capture(self.out) as c:
                topics = c.topics()
            return {"frames": topics.get("/imu", ("", 0))[1], "solutions": topics.get("/nav/fix", ("", 0))[1]}
        finally:
            for p in self.ptys.values():
                p.close()


def thread_names(pid: int) -> dict[int, str]:
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            out[int(task.name)] = (task / "comm").read_text().strip()
        except OSError:
            continue
    return out


def run_round(d: Drive, seconds: float, tmp: Path, run: int, variants: list[str],
              profile: Path | None = None) -> dict[str, dict]:
    streams = stream_window(d, seconds)
    loggers = [Logger(kind, tmp, run, profile) for kind in variants]
    for lg in loggers:
        wait_open(lg.proc.pid, [p.path for p in lg.ptys.values()])
    time.sleep(0.5)
    t0 = time.monotonic() + 0.2
    writers = [w for lg in loggers for w in lg.stream(streams, t0)]
    for lg in loggers:  # the client connects while the first seconds stream, as a user's would
        part = lg.out.with_name(lg.out.name + ".part")
        while lg.watcher is not None and not part.exists() and time.monotonic() < t0 + 30:
            time.sleep(0.05)
        if lg.watcher is not None:
            lg.watcher.start()
    time.sleep(max(0.0, t0 + 3.0 - time.monotonic()))  # the client has subscribed
    c0, w0 = [cpu_seconds(lg.proc.pid) for lg in loggers], time.monotonic()
    t0s = [thread_seconds(lg.proc.pid) for lg in loggers]
    time.sleep(max(0.0, seconds - 3.0))
    c1, w1 = [cpu_seconds(lg.proc.pid) for lg in loggers], time.monotonic()
    t1s = [thread_seconds(lg.proc.pid) for lg in loggers]
    names = [thread_names(lg.proc.pid) for lg in loggers]
    for w in writers:
        w.join(5)
    time.sleep(0.5)
    out = {}
    for lg, a, b, ta, tb, nm in zip(loggers, c0, c1, t0s, t1s, names, strict=True):
        threads = [(tid, nm.get(tid, "?"), (tb[tid] - ta.get(tid, 0.0)) / (w1 - w0)) for tid in sorted(tb)]
        r = {"cpu": (b - a) / (w1 - w0), "threads": threads, **lg.finish()}
        if lg.watcher is not None:
            delays = np.array(lg.watcher.delays, dtype=float) / 1e6
            r.update(received=lg.watcher.received, error=lg.watcher.error,
                     dropped=(lg.watcher.status or {}).get("view", {}).get("dropped"),
                     p50=float(np.percentile(delays, 50)) if len(delays) else float("nan"),
                     p99=float(np.percentile(delays, 99)) if len(delays) else float("nan"),
                     max=float(delays.max()) if len(delays) else float("nan"))
        out[lg.kind] = r
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="streaming window per round (s)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--variants", default="kf,kf+view",
                    help=f"comma-separated: {', '.join(VARIANTS)}, each optionally @DIR (another checkout)")
    ap.add_argument("--threads", action="store_true", help="each thread's share of a core")
    ap.add_argument("--profile", type=Path, metavar="DIR", help="cProfile each logger into DIR")
    args = ap.parse_args()
    variants = args.variants.split(",")
    scenario = scenario_from_dict({
        "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
        "segments": [{"kind": "standstill", "duration": 20}, {"kind": "accelerate", "speed": 12.0},
                     {"kind": "cruise", "duration": START + args.seconds}]})
    d = drive(scenario, seed=11)
    print(f"nominal rates over ptys, kf fusion, {args.seconds:g} s per round (load average "
          f"{os.getloadavg()[0]:.1f}, {os.cpu_count()} cores)")
    print(f"{'round':6} {'variant':14} {'CPU % of a core':>16} {'x no view':>9} {'IMU frames':>10} "
          f"{'/nav/fix':>8} {'received':>8} {'dropped':>7} {'delay p50 ms':>12} {'p99 ms':>7} {'max ms':>7}")
    with tempfile.TemporaryDirectory() as tmp:
        for run in range(args.rounds):
            results = run_round(d, args.seconds, Path(tmp), run, variants, args.profile)
            print(f"round {run}: load average {os.getloadavg()[0]:.1f}")
            base = results["kf"]["cpu"] if "kf" in results else 0.0
            for kind, r in results.items():
                ratio = f"{r['cpu'] / base:.2f}" if base > 0 else "-"
                view = (f"{r['received']:8d} {r['dropped']!s:>7} {r['p50']:12.2f} {r['p99']:7.2f} "
                        f"{r['max']:7.2f}" if "received" in r else f"{'-':>8} {'-':>7} {'-':>12} {'-':>7} "
                                                                 f"{'-':>7}")
                print(f"{run:<6d} {kind:14} {100 * r['cpu']:16.1f} {ratio:>9} {r['frames']:10d} "
                      f"{r['solutions']:8d} {view}", flush=True)
                if r.get("error"):
                    print(f"       client: {r['error']}")
                if args.threads:
                    print("       threads: " + ", ".join(f"{name} {100 * share:.1f}"
                                                         for _, name, share in r["threads"]
                                                         if share >= 0.0005))


if __name__ == "__main__":
    main()
