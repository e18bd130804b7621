"""Decode throughput of each device on a one-hour stream, against a baseline parser run side by side.

    python benchmarks/decode_throughput.py [--minutes 60]

- imu440: 100 Hz S1 (the rig's default), against Aceinna's python-openimu framer + payload parser (the
  vendor's own Python tool for this protocol family; run on a slice, it is slow).
- kvh: 10 Hz $HCHDM, against pynmea2 (line split + pynmea2.parse per sentence, no resync).
- superstar2: see benchmarks/superstar2_vs_gpsdecode.py (against gpsd's C gpsdecode).
Per device four of ours: the streaming decoder (``feed`` in 4 kB reads, as the logger reads a port), the
batch decoder fed the whole stream (the same frames and statistics, with resync), the same handing out
columns (``feed_columns``: the common frames as arrays of their fields, as ``navhil convert`` decodes a
dump), and the batch decoder's kernel alone (framing, checksums, counters; nothing built). Prints MB/s and
frames/s for each and the baseline, and the ratios. Best of several runs.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import math
import random
import time
from collections.abc import Callable

from drivers.frames import HeadingFrame, ImuFrame
from drivers.registry import DEVICES


def imu_stream(seconds: float) -> bytes:
    from drivers.imu440 import encode

    rng = random.Random(1)
    out = bytearray()
    for k in range(int(seconds * 100)):
        out += encode(ImuFrame("imu440", "S1", None,
                               (rng.gauss(0, 1), rng.gauss(0, 1), rng.gauss(-9.8, 0.5)),
                               (rng.gauss(0, 0.05), rng.gauss(0, 0.05), rng.gauss(0, 0.2)),
                               35.0, (35.0, 35.0, 35.0), None, 0, k & 0xFFFF))
    return bytes(out)


def kvh_stream(seconds: float) -> bytes:
    from drivers.kvh import encode

    out = bytearray()
    for k in range(int(seconds * 10)):
        hdg = math.radians((k * 0.37) % 360.0)
        out += encode(HeadingFrame("kvh", "HDM", None, round(hdg, 4)))
    return bytes(out)


def ours(device: str) -> Callable[[bytes], int]:
    def run(data: bytes) -> int:
        dec = DEVICES[device].decoder()
        n = 0
        for k in range(0, len(data), 4096):  # reads of a few kB, as from a port
            n += len(dec.feed(data[k:k + 4096]))
        return n
    return run


def batch(device: str) -> Callable[[bytes], int]:
    def run(data: bytes) -> int:
        dec = DEVICES[device].batch_decoder()
        return len(dec.feed(data)) + len(dec.finish())
    return run


def columns(device: str) -> Callable[[bytes], int]:
    """The batch decoder as convert uses it: the same frames, the common ones as field columns."""
    def run(data: bytes) -> int:
        dec = DEVICES[device].batch_decoder()
        return len(dec.feed_columns(data)) + len(dec.finish())
    return run


def kernel_only(device: str) -> Callable[[bytes], int]:
    """The batch decoder with its frames left unbuilt: what finding and checking the packets costs."""
    def run(data: bytes) -> int:
        dec = DEVICES[device].batch_decoder()
        found = [0]

        def count(arr: object, pos: list, code: object) -> list:
            found[0] += len(pos)
            return []
        dec._build = count  # type: ignore[attr-defined]
        dec.feed(data)
        dec.finish()
        return found[0]
    return run


def openimu_baseline(data: bytes) -> int:
    import json
    from pathlib import Path

    import aceinna
    from aceinna.devices.parsers.dum_packet_parser import common_continuous_parser
    from aceinna.framework.utils.helper import _parse_buffer, calc_crc

    profile = json.loads((Path(aceinna.__file__).parent / "setting/dmu/dmu.json").read_text())
    s1 = next(p for p in profile["userMessages"]["outputPackets"] if p["name"] == "S1")
    n = 0
    with contextlib.redirect_stdout(io.StringIO()):  # it prints a line for each packet it mis-frames
        for p in _parse_buffer(list(data))["result"]:
            calc_crc([0x53, 0x31, len(p["data"]), *p["data"]])
            common_continuous_parser(p["data"], s1, profile["scaling"])
            n += 1
    return n


def pynmea2_baseline(data: bytes) -> int:
    import pynmea2

    n = 0
    for line in data.decode("ascii").splitlines():
        pynmea2.parse(line, check=True)
        n += 1
    return n


def best_of(fn: Callable[[bytes], int], data: bytes, runs: int) -> tuple[float, int]:
    best, n = math.inf, 0
    for _ in range(runs):
        t = time.perf_counter()
        n = fn(data)
        best = min(best, time.perf_counter() - t)
    return best, n


def report(name: str, data: bytes, base_name: str, base: Callable[[bytes], int] | None,
           base_data: bytes, runs: int) -> None:
    mb = len(data) / 1e6
    print(f"{name}: {mb:.1f} MB")
    rates = {}
    runners = (("streaming", ours(name)), ("batch", batch(name)), ("batch columns", columns(name)),
               ("batch kernel only", kernel_only(name)))
    for what, fn in runners:
        t, n = best_of(fn, data, runs)
        rates[what] = mb / t
        print(f"  {what:18s} {mb / t:7.2f} MB/s {n / t:10.0f} frames/s ({n} frames, {t:.3f} s)")
    if base is None:
        print(f"  {base_name}: not installed")
        return
    tb, nb = best_of(base, base_data, max(1, runs // 2))
    mbb = len(base_data) / 1e6
    print(f"  {base_name:18s} {mbb / tb:7.3f} MB/s {nb / tb:10.0f} frames/s ({len(base_data) / 1e6:.2f} MB)")
    ratios = ", ".join(f"{w} {r / (mbb / tb):.1f}x" for w, r in rates.items())
    print(f"  ratios to {base_name}: {ratios}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    secs = a.minutes * 60
    imu = imu_stream(secs)
    have_openimu = importlib.util.find_spec("aceinna") is not None
    report("imu440", imu, "openimu", openimu_baseline if have_openimu else None, imu[:len(imu) // 60],
           a.runs)
    if importlib.util.find_spec("drivers.kvh") is not None:
        kvh = kvh_stream(secs)
        have = importlib.util.find_spec("pynmea2") is not None
        report("kvh", kvh, "pynmea2", pynmea2_baseline if have else None, kvh, a.runs)


if __name__ == "__main__":
    main()
