"""``navhil demo``: the whole rig end to end, here, without hardware.

The simulated rig (``navhil simulate --live``: IMU-440, Superstar II and KVH C100 firmware over the
suburban drive) runs on pty ports for ``--seconds`` s of drive, from a minute into it (cruising, the
receiver's fix long since there); ``navhil log`` records it as it would the real rig (the devices pinged
and configured, raw and decoded channels, live fusion with ``--method kf``) into ``out/demo/drive.mcap``.
Checked: every device answered and was configured, its frames came at its rate, no checksum error, and
the live solution against the simulation's truth (horizontal error p50 / max).

``navhil demo --real``: the gateway's input path on a real drive. Sixty seconds of a real car's MEMS IMU
(the rtklibexplorer drive 0708, BSD-3) are encoded as the IMU-440's S1 packets at 100 Hz, sent by a
separate process over a pty at 115200 baud with the recording's own timing (sped up), read back through
the same port reader and decoder the logger uses, and checked: every packet, bit-exact, and its arrival
time against the schedule.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from drivers import ports, registry
from drivers.frames import NO_FIX, GpsFrame, ImuFrame, frame_to_dict
from drivers.imu440 import Decoder, encode
from drivers.imu440.messages import G
from firmware_sim.rig import RIG, LiveError, LiveSim
from hil.vserial import PtyPair, start_paced_writer
from tools.cli.arguments import SEED, number_arg
from tools.errors import UserError

if TYPE_CHECKING:
    from firmware_sim.streams import Drive

DEMO_IMU = Path(__file__).parent.parent / "demo_data" / "rtklibexplorer_imu_60s.csv"  # in tools/cli/
BAUD = 115200
# rtklibexplorer's IMU axes are x back, y right, z up; the IMU-440's are x forward, y right, z down.
TO_440 = np.array([-1.0, 1.0, -1.0])
SCENARIO = "suburban"
START = 60.0  # s into the drive: cruising at 50 km/h, the receiver's first fix came at 45 s
# per device of the simulated rig: the frame type it streams and the rig's rate (Hz), from the registry
RATES = {n: (registry.get(n).frame, registry.get(n).rate_hz) for n in RIG}
RATE_SHARE = 0.8  # of the nominal frame count a device must deliver over the run (set-up takes some)
MAX_HORIZONTAL = 15.0  # m: the live solution's worst horizontal error allowed (GPS 3 m 1-sigma)
# s navhil log may take to open its ports: its first run on a clone compiles the fusion kernels (numba,
# cached after, docs/architecture.md#real-time-budget), which takes minutes on a small loaded machine
LOGGER_START = 300.0
END_SETTLE = 0.5  # s after the devices' last byte before the logger is stopped
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
STOP_GRACE = 30.0  # s the logger may take to finish its file after SIGTERM when the demo is interrupted


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the whole rig end to end: simulated devices on ptys, navhil log, fusion")
    p.add_argument("--seconds", type=number_arg(), default=20.0, help="seconds of drive to run (default 20)")
    p.add_argument("--speed", type=number_arg(), default=None,
                   help="speed factor (default 1; with --real 2: its 115200 baud line carries at most 3.5)")
    p.add_argument("--seed", type=SEED, default=0, help="which simulated units (default 0)")
    p.add_argument("--real", action="store_true",
                   help="instead: a real drive's IMU through a paced pty, checked bit-exact")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="where to write (default out/demo)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    _make_out(args.out)
    if args.real:
        return run_real(args.out, args.seconds, 2.0 if args.speed is None else args.speed)
    length = _drive_length() - START
    if args.seconds > length:
        raise UserError(f"--seconds {args.seconds:g}: the {SCENARIO} drive has {length:.0f} s after the "
                        f"demo's start at {START:g} s")
    try:
        return run_rig(args.out, args.seconds, 1.0 if args.speed is None else args.speed, args.seed)
    except LiveError as e:  # the rig cannot run as asked (its lines at --speed)
        raise UserError(str(e)) from None


def _drive_length() -> float:
    """Seconds of the demo's scenario (its trajectory at a coarse rate: the length is what counts)."""
    from firmware_sim.segments import load_scenario
    from firmware_sim.trajectory import generate

    return float(generate(load_scenario(SCENARIO), 10.0).t[-1])


def _make_out(out: Path) -> None:
    """The output folder, made if missing; UserError when it cannot be made or written."""
    from tools.capture.atomic import check_output

    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"cannot make --out {out}: {e.strerror}") from None
    check_output(out / "drive.mcap")  # probes that files can be made there


def run_rig(out: Path, seconds: float, speed: float, seed: int) -> int:
    """The simulated rig live on ptys, recorded by ``navhil log`` with live fusion, then checked."""
    from firmware_sim.segments import load_scenario
    from firmware_sim.streams import drive
    from tools.capture.atomic import part_path
    from tools.logger.process import Logger

    output, log_text, config = out / "drive.mcap", out / "log.txt", out / "rig.toml"
    for old in (output, part_path(output)):  # the previous demo's
        old.unlink(missing_ok=True)
    declination = math.degrees(load_scenario(SCENARIO).start.declination)
    config.write_text(f'method = "kf"\ndeclination_deg = {declination:g}\n')
    print(f"demo: the simulated rig ({SCENARIO} drive, seed {seed}, from {START:g} s) on pty ports for "
          f"{seconds:g} s at {speed:g}x, recorded by navhil log with live fusion (kf)")
    print("  starting navhil log (a clone's first run compiles the fusion kernels: about a minute, once)",
          flush=True)
    bauds = {d: registry.get(d).baud for d in RATES}
    with tempfile.TemporaryDirectory(prefix="navhil-demo-") as tmp, LiveSim(Path(tmp)) as sim, \
            open(log_text, "w") as err:
        logger = Logger(sim.paths, bauds, output, ["--config", str(config)], err)
        try:
            d = drive(SCENARIO, seed=seed, duration=START + seconds)  # while the logger starts up
            logger.wait_open(LOGGER_START)
            # Ctrl-C reaches the logger too (one process group), which finishes its file; a SIGTERM or
            # SIGHUP of this process alone stops it here, and the logger is sent SIGINT below
            stop = threading.Event()
            before = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in STOP_SIGNALS}
            try:
                rig = sim.run(d, speed, START)  # the logger pings at once: the devices answer when they start
                while rig.running and not stop.wait(0.1):
                    pass
                if not stop.is_set():
                    time.sleep(END_SETTLE)
                rc = logger.stop()
            finally:
                for sig, handler in before.items():
                    signal.signal(sig, handler)
        finally:
            logger.kill(grace=STOP_GRACE)  # interrupted before it was stopped: it finishes its file
    if stop.is_set():
        print(f"demo: interrupted; navhil log exited {rc} (its output: {log_text})")
        return 130
    lines = [ln.removeprefix("navhil log: ") for ln in log_text.read_text().splitlines()
             if ln.startswith("navhil log: ")]
    for ln in lines:
        print(f"  log: {ln}")
    if rc != 0:
        print(f"demo: FAILED: navhil log exited {rc} (its output: {log_text})")
        return 1
    return _report_rig(output, d, rig.t0, speed, seconds, log_text)


def _report_rig(output: Path, d: Drive, t0: float, speed: float, seconds: float, log_text: Path) -> int:
    from fusion.outages import horizontal_error
    from tools.capture.reader import Capture

    failures = []
    with Capture(output) as c:
        frames = list(c.frames())
        stats = {name: c.decoder_stats(name) for name in RATES}
        setup = {name: c.devices[name].get("setup") for name in RATES}
        nav = c.solutions("kf")
    counts = Counter((f.device, type(f)) for f in frames)
    for name, (kind, rate) in RATES.items():
        n, due, st = counts[(name, kind)], rate * seconds, stats[name]
        s = setup[name] if isinstance(setup[name], dict) else {}
        state = "answered, configured" if s.get("state") == "answered" and s.get("configured") else (
            s.get("state") or str(setup[name]))
        gaps = f", counter gaps {st['packets_lost']} (the unit answering set-up)" if (
            st.get("packets_lost")) else ""
        print(f"  {name:<11} {n:>5} {kind.__name__}s ({n / seconds:.1f} Hz), checksum errors "
              f"{st['checksum_errors']}{gaps}; set-up: {state}")
        if n < RATE_SHARE * due:
            failures.append(f"{name} sent {n} frames, {due:.0f} due")
        if st["checksum_errors"]:
            failures.append(f"{name} had checksum errors")
        if state != "answered, configured":
            failures.append(f"{name} was not set up ({state})")

    def drive_time(t: np.ndarray) -> np.ndarray:  # the logger's clock to the drive's
        return START + (np.asarray(t) - t0) * speed

    fixes = [f for f in frames if isinstance(f, GpsFrame) and f.lat is not None and f.mode not in NO_FIX]
    if len(nav) == 0:
        failures.append("no live solution")
    else:
        horizontal = horizontal_error(nav, d.truth, drive_time(nav["t"]))
        print(f"  live solution: {len(nav)} epochs ({len(nav) / seconds:.1f} Hz) from "
              f"{drive_time(nav['t'][0]):.1f} s of the drive; horizontal error against the truth p50 "
              f"{np.percentile(horizontal, 50):.2f} m, max {horizontal.max():.2f} m")
        if horizontal.max() > MAX_HORIZONTAL:
            failures.append(f"horizontal error up to {horizontal.max():.1f} m (limit {MAX_HORIZONTAL:g} m)")
    if fixes:
        raw = {k: np.array([getattr(f, k) for f in fixes]) for k in ("lat", "lon", "height")}
        gps = horizontal_error(raw, d.truth, drive_time([f.t for f in fixes]))
        print(f"  (the receiver's own fixes, as they arrived: p50 {np.percentile(gps, 50):.2f} m, "
              f"max {gps.max():.2f} m)")
    print(f"  wrote {output} (navhil info / export / plot read it) and {log_text} (the logger's output)")
    print("demo: OK" if not failures else "demo: FAILED: " + "; ".join(failures))
    return 0 if not failures else 1


def demo_frames() -> tuple[np.ndarray, list[ImuFrame]]:
    """The demo drive as IMU-440 S1 frames and their device times (s from the first sample)."""
    rows = np.loadtxt(DEMO_IMU, delimiter=",")
    t = (rows[:, 6] - rows[0, 6]) / 1000.0
    accel = rows[:, 0:3] * G * TO_440
    gyro = np.radians(rows[:, 3:6]) * TO_440
    pairs = zip(accel.tolist(), gyro.tolist(), strict=True)
    temps = (25.0, 25.0, 25.0)
    frames = [ImuFrame("imu440", "S1", None, tuple(a), tuple(w), 25.0, temps, None, 0, k & 0xFFFF)
              for k, (a, w) in enumerate(pairs)]
    return t, frames


def run_real(out: Path, seconds: float, speed: float) -> int:
    """The real drive's IMU as IMU-440 packets through a paced pty, read back and checked bit-exact."""
    t_dev, sent = demo_frames()
    keep = t_dev <= seconds
    t_dev, sent = t_dev[keep], [f for f, k in zip(sent, keep, strict=True) if k]
    wire = [encode(f) for f in sent]
    load = sum(map(len, wire)) * 10 / (t_dev[-1] + 0.01) * speed / BAUD
    if load > 0.95:
        raise UserError(f"at --speed {speed:g} the packets need {load:.0%} of the {BAUD} baud line")
    duration = t_dev[-1] / speed
    print(f"demo: {len(sent)} IMU-440 S1 packets ({t_dev[-1]:.0f} s of a real drive) over a pty at "
          f"{BAUD} baud, {speed:g}x speed ({duration:.1f} s)")
    decoder = Decoder(BAUD)
    got: list[ImuFrame] = []
    with PtyPair() as pty, open(out / "imu440.bin", "wb") as raw:
        port = ports.open_serial(pty.path, BAUD)
        reader = ports.TimedReader(port, BAUD)
        t0 = time.monotonic() + 0.2
        writer = start_paced_writer(pty.master, t_dev, wire, BAUD, t0, speed)
        for data, t in reader.chunks(until=t0 + duration + 1.0):
            raw.write(data)
            got += decoder.feed(data, t)
            if len(got) >= len(sent):
                break
        writer.join(2.0)
        port.close()
    with open(out / "imu.jsonl", "w") as f:
        for fr in got:
            f.write(json.dumps(frame_to_dict(fr)) + "\n")
    return _report(sent, got, t0 + t_dev / speed, decoder, out)


def _report(sent: list[ImuFrame], got: list[ImuFrame], due: np.ndarray, decoder: Decoder, out: Path) -> int:
    exact = sum(1 for a, b in zip(sent, got, strict=False) if encode(a) == encode(b))
    err_ms = (np.array([f.t for f in got]) - due[:len(got)]) * 1e3
    acc = np.array([f.accel for f in got])
    gyr = np.degrees(np.array([f.gyro for f in got]))
    s = decoder.stats.as_dict()
    print(f"  received {len(got)}/{len(sent)} packets, {exact} bit-exact, lost by counter "
          f"{s.get('packets_lost', 0)}, checksum errors {s['checksum_errors']}, bytes discarded "
          f"{s['bytes_discarded']}")
    print(f"  arrival time - schedule: p50 {np.percentile(err_ms, 50):.3f} ms, "
          f"p99 {np.percentile(err_ms, 99):.3f} ms, max {err_ms.max():.3f} ms")
    peak = np.abs(gyr).max(axis=0)
    print(f"  specific force |f| mean {np.linalg.norm(acc, axis=1).mean():.3f} m/s^2; gyro max "
          f"|x| {peak[0]:.1f}, |y| {peak[1]:.1f}, |z| {peak[2]:.1f} deg/s")
    print(f"  wrote {out / 'imu440.bin'} (bytes as read) and {out / 'imu.jsonl'} (frames)")
    ok = len(got) == len(sent) == exact
    print("demo: OK" if ok else "demo: FAILED: packets were lost or altered")
    return 0 if ok else 1
