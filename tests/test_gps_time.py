"""The host clock against GPS time: one ``/time/gps`` message per fix with a date (offset and drift from
``drivers.clock.DeviceClock``'s online fit), the estimate in the metadata, and ``navhil info`` printing
it; chrony / PPS presence noted."""

from __future__ import annotations

import json
import random
import subprocess

import pytest

from drivers.frames import GpsFrame
from tests.test_logger import (
    FLAGS,
    NAVHIL,
    ROOT,
    log_metadata,
    ports,  # noqa: F401  (a fixture)
    start_logger,
    stop_logger,
    stream,
    wait_drained,
    write_streams,
)
from tools.capture.reader import Capture
from tools.logger.gps_time import GpsTime, clock_sync

ORIGIN_NS = 1_797_000_000_000_000_000


def _fix(t: float, utc: float) -> GpsFrame:
    return GpsFrame(t=t, device="superstar2", kind="20", lat=0.5, lon=2.0, height=10.0, mode="3d", utc=utc)


def test_offset_along_the_least_delayed_fixes_and_drift_in_ppm():
    rng = random.Random(3)
    g = GpsTime(ORIGIN_NS)
    drift = 50e-6  # the host clock runs 50 ppm fast
    utc0 = 1_797_000_100.0
    msg = None
    for k in range(600):
        delay = 0.020 + rng.expovariate(1 / 0.005)  # receiver latency and read jitter: never early
        msg = g.add(_fix(100.0 + k * (1 + drift) + delay, utc0 + k))
    assert msg is not None and msg["fixes"] == 600
    assert msg["drift_ppm"] == pytest.approx(50.0, abs=3.0)
    true_offset = ORIGIN_NS / 1e9 + 100.0 + 599 * (1 + drift) - (utc0 + 599)  # host - GPS at the last
    assert msg["offset_s"] - true_offset == pytest.approx(0.020, abs=0.003)  # the least-delayed fixes
    assert g.summary()["offset_s"] == msg["offset_s"]
    assert g.add(GpsFrame(t=1.0, device="superstar2", kind="20", mode="init")) is None  # no date: no estimate


def test_clock_sync_is_noted_and_depends_on_nothing():
    sync = clock_sync()
    assert set(sync) == {"chrony_running", "chronyc", "pps"}
    assert isinstance(sync["pps"], list)


def test_logger_writes_time_gps_per_fix_and_info_prints_the_offset(ports, tmp_path):  # noqa: F811
    out = tmp_path / "drive.mcap"
    streams = {name: stream(name, 0.0, 4.0) for name in FLAGS}
    proc = start_logger(ports, out, "--method", "none", "--no-setup")
    _, writers = write_streams(ports, streams)
    for w in writers:
        w.join(30)
    for p in ports.values():
        wait_drained(p)
    rc, err = stop_logger(proc)
    assert rc == 0, err
    with Capture(out) as c:
        assert c.topics()["/time/gps"][0] == "navhil.GpsTime"
        times = list(c.decoded("/time/gps"))
        fixes = [f for f in c.frames(["superstar2"]) if isinstance(f, GpsFrame) and f.utc is not None]
        assert set(c.metadata["clock_sync"]) == {"chrony_running", "chronyc", "pps"}
        origin = c.origin_ns
    assert len(times) == len(fixes) >= 3
    for (t, m), f in zip(times, fixes, strict=True):
        assert t == pytest.approx(f.t, abs=1e-9) and m["utc"] == f.utc
        assert m["raw_offset_s"] == pytest.approx(origin / 1e9 - f.utc + f.t, abs=1e-6)
        assert m["offset_s"] <= m["raw_offset_s"] + 1e-6  # the lower envelope: never later than a fix
    summary = log_metadata(out)["gps_time"]
    assert summary["offset_s"] == times[-1][1]["offset_s"] and summary["fixes"] == len(fixes)
    r = subprocess.run([*NAVHIL, "info", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert f"host clock - GPS = {summary['offset_s']:+.6f} s" in r.stdout
    r = subprocess.run([*NAVHIL, "info", str(out), "--json"], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert json.loads(r.stdout)["gps_time"]["offset_s"] == summary["offset_s"]
