"""Superstar II decode speed against gpsd's C ``gpsdecode`` on the same bytes.

    python benchmarks/superstar2_vs_gpsdecode.py [--minutes 60] [--runs 7]

Streams of a one-hour drive: "mixed" is what the rig's port carries at 1 Hz (message #20, GGA, RMC);
"binary" is #20 alone. Ours: the streaming ``Decoder.feed`` in 4 kB reads, in this process, and the batch
decoder (``drivers.superstar2.batch``, what ``navhil convert`` uses) fed the whole stream: the same
frames and statistics, resync included. gpsdecode: ``gpsdecode -j`` as a subprocess, bytes on stdin,
wall time including its start-up (about 1.5 ms here) and its JSON output. They run in turn, best of
``--runs`` each.
"""

from __future__ import annotations

import argparse
import calendar
import math
import shutil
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
    for name, nmea in (("mixed", True), ("binary", False)):
        data = drive(secs, nmea)
        mb = len(data) / 1e6
        t = tb = tg = math.inf
        n = nb = ng = 0
        for _ in range(args.runs):  # in turn, so a busy machine slows all alike
            dt, n = timed(ours, data)
            t = min(t, dt)
            dt, nb = timed(ours_batch, data)
            tb = min(tb, dt)
            if exe is not None:
                dt, ng = timed(gpsdecode(exe), data)
                tg = min(tg, dt)
        assert nb == n, "the batch decoder gives the streaming decoder's frames"
        line = (f"{name:6s} {mb:.2f} MB | streaming {mb / t:6.2f} MB/s {t * 1e3:7.1f} ms | "
                f"batch {mb / tb:6.2f} MB/s {tb * 1e3:7.1f} ms ({n} frames) | ")
        if exe is None:
            print(line + "gpsdecode: not installed (Debian gpsd-clients)")
            continue
        print(line + f"gpsdecode {mb / tg:6.2f} MB/s {tg * 1e3:7.1f} ms ({ng} TPV) | "
                     f"streaming/gpsdecode {tg / t:.2f}x, batch/gpsdecode {tg / tb:.2f}x")


if __name__ == "__main__":
    main()
