"""Arrival-time error of a paced replay over ptys, against python-can's MessageSync and plain time.sleep
pacing run side by side.

    python benchmarks/replay_timing.py [--seconds 10]

The rig's traffic (100 Hz IMU-440 S1, 1 Hz Superstar II #20, 10 Hz KVH HDM: hil.timing.rig_schedule), one
pty per device at its baud, sent by a process of its own and read in other processes with
drivers.ports.TimedReader (the logger's reader), a process per port unless the row says threads. Error =
|frame t as the reader stamps it - the first byte's scheduled time| per frame, in microseconds
(hil.timing.compare).

- hil.replay, one process: all ports in one process, bytes paced at each port's line rate.
- hil.replay, process per port: the same with a process per port (three spinners on two cores).
- hil.replay, one process, RT: sender and readers at SCHED_FIFO priority (needs CAP_SYS_NICE).
- hil.replay, receiver threads: the reader reads all three ports from one process, a thread per port
  (the RT row: with the reader process at SCHED_FIFO).
- can.MessageSync: python-can's replay iterator (sleeps to an absolute perf_counter schedule), each packet
  written whole when it is due.
- time.sleep: sleep the interval to the next packet after each write (a relative schedule).

MessageSync and time.sleep write a packet all at once, so the reader, which dates a read's first byte by
the line time of the bytes it read, dates it that much early; at 4800 baud a 19-byte HDM is 40 ms. This
is the error a logger would record from such a replay, so it is counted as it is.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import time
from collections.abc import Callable
from dataclasses import dataclass

import can

from hil import replay, timing
from hil.timing import RIG_BAUDS, SerialSource, rig_schedule
from hil.vserial import PtyPair, wait_until

Schedules = dict[str, timing.Schedule]
QUANTILES = ("p50", "p99", "max")
# SCHED_FIFO priorities of the "RT" row: the receiver above the sender, so a reader is never kept waiting
# behind the replayer's last spin before a deadline
RT_SENDER, RT_RECEIVER = 10, 20


def _merged(sched: Schedules, fds: dict[str, int]) -> list[tuple[float, int, bytes]]:
    return sorted((t, fds[name], data) for name, s in sched.items() for t, data in s)


def _message_sync(items: list[tuple[float, int, bytes]], t0: float) -> None:
    msgs = [can.Message(timestamp=t, channel=fd, data=b"") for t, fd, _ in items]
    payload = {id(m): data for m, (_, _, data) in zip(msgs, items, strict=True)}
    wait_until(t0)
    for m in can.MessageSync(msgs, timestamps=True, skip=3600.0):
        os.write(m.channel, payload[id(m)])


def _plain_sleep(items: list[tuple[float, int, bytes]], t0: float) -> None:
    wait_until(t0)
    last = items[0][0]
    for t, fd, data in items:
        time.sleep(max(0.0, t - last))
        last = t
        os.write(fd, data)


def _baseline(pace: Callable[[list[tuple[float, int, bytes]], float], None]) -> Callable:
    def run(sched: Schedules, ptys: dict[str, PtyPair], t0: float) -> Schedules:
        items = _merged(sched, {n: p.master for n, p in ptys.items()})
        proc = mp.get_context("fork").Process(target=pace, args=(items, t0), daemon=True)
        proc.start()
        proc.join()
        origin = items[0][0]
        return {n: [(t0 + t - origin, data) for t, data in s] for n, s in sched.items()}
    return run


def _ours(per_port: bool, realtime: int | None = None) -> Callable:
    def run(sched: Schedules, ptys: dict[str, PtyPair], t0: float) -> Schedules:
        tracks = [replay.SerialTrack(n, ptys[n].master, s, RIG_BAUDS[n]) for n, s in sched.items()]
        result = replay.replay(tracks, t0=t0, per_port=per_port, realtime=realtime)
        return {n: result.schedule(n) for n in sched}
    return run


@dataclass(frozen=True)
class Method:
    send: Callable[[Schedules, dict[str, PtyPair], float], Schedules]
    realtime: int | None = None  # SCHED_FIFO priority of the receiving processes
    threads: bool = False  # the receiver reads every port from one process, a thread per port


METHODS = {
    "hil.replay, one process": Method(_ours(per_port=False)),
    "hil.replay, process per port": Method(_ours(per_port=True)),
    "hil.replay, one process, RT": Method(_ours(per_port=False, realtime=RT_SENDER), realtime=RT_RECEIVER),
    "hil.replay, receiver threads": Method(_ours(per_port=False), threads=True),
    "hil.replay, RT, recv threads": Method(_ours(per_port=False, realtime=RT_SENDER), realtime=RT_RECEIVER,
                                           threads=True),
    "can.MessageSync": Method(_baseline(_message_sync)),
    "time.sleep": Method(_baseline(_plain_sleep)),
}


def measure(method: Method, sched: Schedules, seconds: float) -> tuple[dict, float]:
    """One run: (hil.timing.compare result, CPU s used by the sender and receiver per wall s)."""
    ptys = {n: PtyPair() for n in sched}
    try:
        cpu0 = _children_cpu()
        with timing.record({n: SerialSource(p.path, RIG_BAUDS[n]) for n, p in ptys.items()},
                           until=time.monotonic() + seconds + 30, realtime=method.realtime,
                           per_port=not method.threads) as rec:
            t0 = time.monotonic() + 0.3
            sent = method.send(sched, ptys, t0)
            time.sleep(0.1)  # the last bytes reach the reader
            rec.stop()
            got = rec.wait(30)
        wall = time.monotonic() - t0
        cpu = (_children_cpu() - cpu0) / wall
    finally:
        for p in ptys.values():
            p.close()
    return timing.compare(sent, got, RIG_BAUDS), cpu


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="schedule length per method (default 10)")
    args = ap.parse_args()
    sched = rig_schedule(args.seconds)
    n = {k: len(v) for k, v in sched.items()}
    print(f"replay timing: {args.seconds:g} s of rig traffic per method ({n['imu440']} S1 at 115200, "
          f"{n['superstar2']} #20 at 19200, {n['kvh']} HDM at 4800 baud), {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f} at start")
    print("error = |reader's frame t - scheduled first-byte time|, us; cpu = sender + receiver CPU s per s")
    head = f"{'method':<30}{'device':<12}{'recv':>9}{'lost':>5}{'p50':>9}{'p99':>9}{'max':>9}{'cpu':>6}"
    print(head)
    print("-" * len(head))
    p99 = {}
    for name, method in METHODS.items():
        result, cpu = measure(method, sched, args.seconds)
        for row, (dev, d) in enumerate(result["devices"].items()):
            e = d["error_us"]
            cells = "".join(f"{'-' if e[q] is None else format(e[q], '.0f'):>9}" for q in QUANTILES)
            label, load = (name, f"{cpu:6.2f}") if row == 0 else ("", "")
            print(f"{label:<30}{dev:<12}{d['received']:>4}/{d['sent']:<4}{d['lost']:>5}{cells}{load}")
            p99[name, dev] = e["p99"]
    print()
    for ours in ("hil.replay, one process", "hil.replay, one process, RT"):
        for base in ("can.MessageSync", "time.sleep"):
            ratios = ", ".join(f"{dev} {p99[base, dev] / p99[ours, dev]:.1f}x" for dev in sched
                               if p99[base, dev] is not None and p99[ours, dev])
            print(f"p99 of {base} / {ours}: {ratios}")
    for row in ("hil.replay, one process", "hil.replay, one process, RT"):
        goal = max(p99[row, dev] for dev in sched)
        print(f"goal p99 < 500 us, {row}: {'met' if goal < 500 else 'NOT met'} (worst device {goal:.0f} us)")
    print(f"load average {os.getloadavg()[0]:.2f} at end (other work on the machine delays the pty's kernel "
          "worker and the reader)")


if __name__ == "__main__":
    main()
