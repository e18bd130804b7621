"""Superstar II decode speed against gpsd's C ``gpsdecode`` on the same bytes.

    python benchmarks/superstar2_vs_gpsdecode.py [--minutes 60] [--runs 7]

Streams of a one-hour drive: "mixed" is what the rig's port carries at 1 Hz (message #20, GGA, RMC);
"binary" is #20 alone. Ours, in this process: the streaming ``Decoder.feed`` in 4 kB reads; the batch
decoder (``drivers.superstar2.batch``) fed the whole stream, handing out frame objects (``feed``); and
the same decoder handing out columns (``feed_columns``: each kind's fields as arrays, no frame objects),
which is what ``navhil convert`` takes. All three give the same frames and statistics, resync included.
gpsdecode: ``gpsdecode -j`` as a subprocess, bytes on stdin, wall time including its start-up (about
1.5 ms here) and its JSON output. Every one runs in turn, ``--runs`` times; printed are the best and the
median of each and the ratios of gpsdecode's to ours (best to best, median to median), since gpsdecode's
time as a subprocess moves most between runs.

Which comparison is fair: gpsdecode decodes every sentence into its fields and prints them, so a
consumer has each fix as a record it can read. Our frames row does the same (a ``GpsFrame`` per message
with every field and ``extra``); the columns row stops at arrays of the fields, which is all convert
needs, and is the lighter job.
"""

from __future__ import annotations

import argparse
import calendar
import math
import shutil
import statistics
import subprocess
import time
from collections.abc import Callable

from drivers.frames import GpsFrame
from drivers.superstar2 import Decoder, encode
from drivers.superstar2.batch import Decoder as BatchDecoder

DEV = "superstar2"
READ = 4096


def drive(seconds: int, nmea: bool) -> bytes:
    """A vehicle going round a 2 km circle at 15 m/s, one epoch a second."""
    t0 = calendar.timegm((2024, 3, 23, 12, 0, 0))
    lat0, lon0, r = math.radians(32.1), math.radians(-96.7), 2000.0 / 6.378e6
    out = bytearray()
    for k in range(seconds):
        a = 15.0 * k / 2000.0
        lat, lon = lat0 + r * math.sin(a), lon0 + r * (1 - math.cos(a)) / math.cos(lat0)
        track = (a + math.pi / 2) % (2 * math.pi)
        vel = (15.0 * math.sin(track), 15.0 * math.cos(track), 0.0)
        utc = float(t0 + k)
        out += encode(GpsFrame(DEV, "ss2-20", None, lat=lat, lon=lon, height=150.0, vel_enu=vel, speed=15.0,
                               track=track, hfom=2.5, vfom=4.0, hdop=0.9, vdop=1.5, sats=8, mode="3d",
                               utc=utc, extra={"op_mode": 3}))
        if nmea:
            out += encode(GpsFrame(DEV, "GGA", None, lat=lat, lon=lon, height=150.0, hdop=0.9, sats=8,
                                   mode="3d", tod=utc % 86400.0, extra={"talker": "GP", "quality": 1,
                                                                        "geoid_sep": -24.0}))
            out += encode(GpsFrame(DEV, "RMC", None, lat=lat, lon=lon, speed=15.0, track=track, mode="2d",
                                   utc=utc))
    return bytes(out)


def ours(data: bytes) -> int:
    dec = Decoder()
    n = 0
    for k in range(0, len(data), READ):
        n += len(dec.feed(data[k:k + READ]))
    return n + len(dec.finish())


def ours_batch(data: bytes) -> int:
    dec = BatchDecoder()
    return len(dec.feed(data)) + len(dec.finish())


def ours_columns(data: bytes) -> int:
    dec = BatchDecoder()
    return len(dec.feed_columns(data)) + len(dec.finish())


def gpsdecode(exe: str) -> Callable[[bytes], int]:
    def run(data: bytes) -> int:
        out = subprocess.run([exe, "-j"], input=data, capture_output=True, check=True).stdout
        return out.count(b'"class":"TPV"')
    return run


def timed(fn: Callable[[bytes], int], data: bytes) -> tuple[float, int]:
    t = time.perf_counter()
    n = fn(data)
    return time.perf_counter() - t, n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=7)
    args = ap.parse_args()
    exe = shutil.which("gpsdecode")
    secs = int(args.minutes * 60)
    runners: list[tuple[str, Callable[[bytes], int]]] = [
        ("streaming", ours), ("batch frames", ours_batch), ("batch columns", ours_columns)]
    if exe is not None:
        runners.append(("gpsdecode", gpsdecode(exe)))
    else:
        print("gpsdecode: not installed (Debian gpsd-clients)")
    for name, nmea in (("mixed", True), ("binary", False)):
        data = drive(secs, nmea)
        mb = len(data) / 1e6
        times: dict[str, list[float]] = {r: [] for r, _ in runners}
        counts: dict[str, int] = {}
        for _, fn in runners:  # once unmeasured: imports, numba's cached kernels loaded
            fn(data)
        for _ in range(args.runs):  # in turn, so a busy machine slows all alike
            for r, fn in runners:
                dt, counts[r] = timed(fn, data)
                times[r].append(dt)
        assert counts["batch frames"] == counts["batch columns"] == counts["streaming"], \
            "the batch decoder gives the streaming decoder's frames"
        print(f"{name}: {mb:.2f} MB, {counts['streaming']} frames, {args.runs} runs each in turn")
        g = times.get("gpsdecode")
        for r, _ in runners:
            best, med = min(times[r]), statistics.median(times[r])
            line = (f"  {r:13s} best {best * 1e3:7.1f} ms {mb / best:6.2f} MB/s | median {med * 1e3:7.1f} ms"
                    f" | spread {max(times[r]) / best:.2f}x")
            if g is not None and r != "gpsdecode":
                line += (f" | gpsdecode/ours best {min(g) / best:.2f}x, median "
                         f"{statistics.median(g) / med:.2f}x")
            elif r == "gpsdecode":
                line += f" ({counts[r]} TPV)"
            print(line)


if __name__ == "__main__":
    main()
