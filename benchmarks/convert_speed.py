"""navhil convert on a one-hour three-device capture, against decoding the same bytes alone, run side by side.

    python benchmarks/convert_speed.py [--minutes 60] [--scenario urban-ring] [--keep DIR] [--profile]
    python benchmarks/convert_speed.py --kind capture [--minutes 60] [--profile]

The input is the raw dumps (no times) of firmware_sim's drive: IMU-440 S1 at 100 Hz, Superstar II #20 at
1 Hz, KVH $HCHDM at 10 Hz, each device's bytes as its port delivered them. Prints the conversion's CPU
time (and wall time, real-time factor) beside two baselines that decode the same bytes in 64 KiB pieces
into frames and write nothing (the registry's batch decoders and its streaming decoders, which the
logger uses), each side the faster of two runs interleaved, convert's CPU ratio to the first, the same
conversion with the `mcap` package's writer building the records (which must give the same bytes),
the size of the capture, and how far the rebuilt times are from the simulator's send times (after the
constant offset each device's placement has).

``--kind capture`` converts instead what a fleet's logging units bring back: a capture of the whole rig
(``navhil simulate`` of the same drive: raw channels with every read's first-byte and delivery time,
the decoded channels, the truth), against reading its raw channels and decoding them alone (the batch
decoders fed the reads many at once, and the streaming ones read by read), each side the faster of two
runs interleaved.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from drivers import registry
from drivers.j1939 import Decoder as J1939Decoder
from firmware_sim.streams import drive
from tools.capture import CAN_DEVICE
from tools.capture.codecs import can_message
from tools.capture.convert import convert
from tools.capture.dumps.raw import CHUNK
from tools.capture.reader import Capture


def decode_only(paths: dict[str, Path], batch: bool = True) -> tuple[float, float, int]:
    """Wall and CPU seconds and frames to decode every dump with its registry decoder (batch or
    streaming) into frames, nothing written."""
    start, cpu = time.perf_counter(), time.process_time()
    frames = 0
    for device, path in paths.items():
        data = path.read_bytes()
        dev = registry.get(device)
        dec = dev.batch_decoder() if batch else dev.decoder()
        for i in range(0, len(data), CHUNK):
            frames += len(dec.feed(data[i:i + CHUNK], 0.0))
        frames += len(dec.finish())
    return time.perf_counter() - start, time.process_time() - cpu, frames


def timed_convert(paths: dict[str, Path], out: Path) -> tuple[float, float, dict]:
    """Wall and CPU seconds of ``convert`` of the dumps, and its summary."""
    start, cpu = time.perf_counter(), time.process_time()
    summary = convert(list(paths.values()), out)
    return time.perf_counter() - start, time.process_time() - cpu, summary


GROUP = 1 << 16  # reads fed to a batch decoder at once


def decode_capture(path: Path, batch: bool = True) -> tuple[float, float, int]:
    """Wall and CPU seconds and frames to read a capture's raw channels and decode them with the
    registry's decoders at the recorded bauds (batch: many reads at once; else read by read) and the CAN
    bus with the J1939 decoder, nothing written."""
    start, cpu = time.perf_counter(), time.process_time()
    frames = 0
    with Capture(path) as c:
        for device in c.raw_devices():
            if device == CAN_DEVICE:  # the wheel-speed bus, through the J1939 decoder as convert does
                j1939 = J1939Decoder()
                frames += sum(len(j1939.feed_message(can_message(t, data))) for t, data in c.raw(device))
                continue
            dev = registry.get(device)
            baud = c.devices.get(device, {}).get("baud")
            dec = dev.batch_decoder(baud) if batch else dev.decoder(baud)
            reads = list(c.reads(device))
            if batch:
                for a in range(0, len(reads), GROUP):
                    group = reads[a:a + GROUP]
                    ends = np.cumsum([len(d) for _, _, d in group], dtype=np.int64)
                    joined = b"".join(d for _, _, d in group)
                    cols, _ = dec.feed_reads(joined, ends,  # type: ignore[attr-defined]
                                             np.array([t for t, _, _ in group]),
                                             np.array([np.nan if te is None else te for _, te, _ in group]))
                    frames += len(cols)
            else:
                for t, t_read, data in reads:
                    frames += len(dec.feed(data, t, t_read))
            frames += len(dec.finish())
    return time.perf_counter() - start, time.process_time() - cpu, frames


def capture_main(args: argparse.Namespace) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        where = args.keep or Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        src = where / "rig.mcap"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "tools.cli", "simulate", args.scenario, "--seed", "1",
                        "--duration", str(args.minutes * 60.0), "-o", str(src), "--no-progress"], check=True,
                       stderr=subprocess.DEVNULL)
        with Capture(src) as c:
            counts = {t: n for t, (_, n) in c.topics().items() if t.endswith("/raw")}
        print(f"simulated {args.scenario} seed 1 as a capture, {args.minutes * 60:.0f} s, in "
              f"{time.perf_counter() - t0:.0f} s: {src.stat().st_size / 1e6:.1f} MB, reads "
              + ", ".join(f"{t} {n}" for t, n in counts.items()))
        out = where / "converted.mcap"
        convert([src], where / "warm.mcap")  # imports, numba's cached kernels loaded
        decode_capture(src)
        runs = [(decode_capture(src), timed_convert({"rig": src}, out)) for _ in range(2)]
        base, base_cpu, base_frames = min((r[0] for r in runs), key=lambda r: r[1])
        conv, conv_cpu, summary = min((r[1] for r in runs), key=lambda r: r[1])
        _, streaming_cpu, streaming_frames = decode_capture(src, batch=False)
        cpu = time.process_time()
        with Capture(src) as c:
            n_reads = sum(1 for d in c.raw_devices() for _ in c.reads(d))
        read_cpu = time.process_time() - cpu
        if args.profile:
            profile({"rig": src}, where / "profiled.mcap")
        span = args.minutes * 60.0
        frames = summary["inputs"][0]["frames"]
        print(f"convert of the capture: {conv_cpu:.2f} s CPU ({conv:.2f} s wall) for {span:.0f} s of drive "
              f"({span / conv_cpu:.0f}x real time on one core), {frames} frames, output "
              f"{out.stat().st_size / 1e6:.1f} MB")
        print(f"baseline, reading the raw channels and decoding them into frames only: {base_cpu:.2f} s CPU "
              f"({base:.2f} s wall) with the batch decoders ({base_frames} frames); {streaming_cpu:.2f} s "
              f"CPU with the streaming ones read by read ({streaming_frames} frames); reading the "
              f"{n_reads} reads alone {read_cpu:.2f} s CPU")
        print(f"ratio convert / decode-only (batch), CPU: {conv_cpu / base_cpu:.2f}")
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        print(f"load average at the end: {load} (other processes share the cores)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--scenario", default="urban-ring", help="a shipped scenario at least that long")
    ap.add_argument("--keep", type=Path, default=None, help="keep the dumps and the capture here")
    ap.add_argument("--profile", action="store_true", help="profile a third conversion (cProfile, top 25)")
    ap.add_argument("--kind", choices=("dumps", "capture"), default="dumps",
                    help="convert raw dumps (default) or a capture of the whole rig")
    args = ap.parse_args()
    if args.kind == "capture":
        capture_main(args)
        return
    t0 = time.perf_counter()
    d = drive(args.scenario, seed=1, duration=args.minutes * 60.0)
    print(f"simulated {args.scenario} seed 1, {d.truth['t'][-1]:.0f} s, in {time.perf_counter() - t0:.1f} s")
    with tempfile.TemporaryDirectory() as tmp:
        where = args.keep or Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        paths = {dev: where / f"{dev}.bin" for dev in d.streams}
        for dev, writes in d.streams.items():
            paths[dev].write_bytes(b"".join(data for _, data in writes))
            print(f"  {dev}: {paths[dev].stat().st_size / 1e6:.2f} MB, {len(writes)} writes")
        out = where / "capture.mcap"
        timed_convert(paths, where / "warm.mcap")  # imports, numba's cached kernels loaded
        # each side twice, interleaved, the faster of each kept: the machine is shared
        runs = [(decode_only(paths), timed_convert(paths, out)) for _ in range(2)]
        base, base_cpu, base_frames = min((r[0] for r in runs), key=lambda r: r[1])
        conv, conv_cpu, summary = min((r[1] for r in runs), key=lambda r: r[1])
        _, streaming_cpu, _ = decode_only(paths, batch=False)
        # the same conversion with the mcap package's writer building the records: same bytes, its time
        out_mcap = where / "capture-mcap-writer.mcap"
        os.environ["NAVHIL_MCAP_WRITER"] = "mcap"
        try:
            start, cpu = time.perf_counter(), time.process_time()
            convert(list(paths.values()), out_mcap)
            with_mcap, with_mcap_cpu = time.perf_counter() - start, time.process_time() - cpu
        finally:
            del os.environ["NAVHIL_MCAP_WRITER"]
        same = out.read_bytes() == out_mcap.read_bytes()
        if args.profile:
            profile(paths, where / "profiled.mcap")
        frames = sum(s["frames"] for s in summary["inputs"])
        span = float(d.truth["t"][-1])
        print(f"convert: {conv_cpu:.2f} s CPU ({conv:.2f} s wall) for {span:.0f} s of drive "
              f"({span / conv_cpu:.0f}x real time on one core), {frames} frames, capture "
              f"{out.stat().st_size / 1e6:.1f} MB")
        print(f"baseline, decoding the same bytes into frames only: {base_cpu:.2f} s CPU ({base:.2f} s wall) "
              f"with the batch decoders ({base_frames} frames); {streaming_cpu:.2f} s CPU with the streaming "
              "ones")
        print(f"ratio convert / decode-only (batch), CPU: {conv_cpu / base_cpu:.2f}")
        print(f"with the mcap package's writer building the records: {with_mcap_cpu:.1f} s CPU "
              f"({with_mcap:.1f} s wall), {'the same bytes' if same else 'OTHER BYTES'}")
        print("rebuilt times against the simulator's send times (each device's constant offset removed):")
        report_times(out, d.streams)
        by_rate = where / "kvh-by-rate.mcap"
        convert([paths["kvh"]], by_rate, rates={"kvh": 10.0})
        print("the KVH dump again with --rate kvh=10 (the rig's 600 sentences a minute):")
        report_times(by_rate, {"kvh": d.streams["kvh"]})


def profile(paths: dict[str, Path], out: Path) -> None:
    import cProfile
    import pstats

    pr = cProfile.Profile()
    pr.enable()
    convert(list(paths.values()), out)
    pr.disable()
    pstats.Stats(pr).sort_stats("tottime").print_stats(25)


def report_times(path: Path, streams: dict[str, list[tuple[float, bytes]]]) -> None:
    with Capture(path) as c:
        for dev, writes in streams.items():
            got = np.array([t for t, _ in c.raw(dev)])
            sent = np.array([t for t, _ in writes])
            if len(got) != len(sent):
                print(f"  {dev}: {len(got)} messages rebuilt for {len(sent)} writes")
                continue
            err = got - sent
            offset = float(np.median(err))
            worst = float(np.max(np.abs(err - offset)))
            print(f"  {dev} ({c.devices[dev]['time'].split(' (')[0].split(';')[0]}): offset "
                  f"{offset * 1e3:+.1f} ms, max |error - offset| {worst * 1e3:.2f} ms, "
                  f"drift over the drive {(err[-1] - err[0]):+.3f} s")

if __name__ == "__main__":
    main()
