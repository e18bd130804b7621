"""The live recorder releases frames to fusion as soon as no port can still deliver one that began
earlier (``Recorder.watch``), instead of always holding them ``FUSE_DELAY``: the navigator still sees
every frame in first-byte order, so the live solutions are the batch run's over the capture.

The first test plays a drive's bytes into the recorder's step functions as the port readers deliver
them (each device's writes cut into reads of a few bytes, in the order those reads return, each port
found empty after its read and at each read timeout while silent); the second runs ``navhil log
--method kf --can-out`` on ptys.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from drivers import j1939
from drivers.frames import Frame
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from fusion import navigator
from hil.canlink import SlcanHub
from tests import test_logger as logger
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter
from tools.logger.recorder import FUSE_DELAY, Recorder, make_navigator

READ = 16  # bytes a port hands over at a time: a #20 (77 bytes) arrives in five reads
TIMEOUT = 0.05  # s: a reader waiting for bytes finds its port empty this often (drivers.ports.open_serial)


class Stepped:
    """The live navigator, and what it was given when: (frame's first byte, the clock at the step)."""

    def __init__(self, nav, clock: list[float]) -> None:
        self.nav, self.clock = nav, clock
        self.steps: list[tuple[float, float]] = []

    def step(self, f: Frame):
        self.steps.append((f.t, self.clock[0]))
        return self.nav.step(f)

    def finish(self):
        return self.nav.finish()

    def __getattr__(self, name):
        return getattr(self.nav, name)


def _reads(d, bauds: dict[str, int]) -> list[tuple[float, str, float, bytes]]:
    """Every device write cut into reads of ``READ`` bytes: (returned at, device, first byte, bytes)."""
    out = []
    for name, schedule in d.streams.items():
        byte = 10.0 / bauds[name]
        for t, data in schedule:
            for k in range(0, len(data), READ):
                piece = data[k:k + READ]
                first = t + k * byte
                out.append((first + len(piece) * byte, name, first, piece))
    return sorted(out, key=lambda r: (r[0], r[1]))


def test_frames_go_to_fusion_in_first_byte_order_without_the_fixed_hold(tmp_path):
    scenario = scenario_from_dict({
        "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
        "segments": [{"kind": "standstill", "duration": 2}, {"kind": "accelerate", "speed": 10.0},
                     {"kind": "cruise", "duration": 56}]})
    d = drive(scenario, seed=3)
    bauds = {n: d.devices[n]["baud"] for n in d.streams}
    clock = [0.0]
    nav = Stepped(make_navigator("kf"), clock)
    w = CaptureWriter(tmp_path / "live.mcap", {"source": "test"})
    rec = Recorder(w, bauds, nav)
    rec.watch(bauds)
    reads = _reads(d, bauds)
    firsts = {n: [r[2] for r in reads if r[1] == n] for n in bauds}  # each port's reads' first bytes
    nxt = dict.fromkeys(bauds, 0)
    last = dict.fromkeys(bauds, -math.inf)
    for t_read, name, first, piece in reads:
        clock[0] = t_read
        rec.raw(name, first, piece, t_read)
        nxt[name] += 1
        last[name] = t_read  # the read took all the port held: empty when it returned ...
        for n in bauds:  # ... and found empty again at each read timeout until its next byte came
            if math.isfinite(last[n]):
                tick = last[n] + TIMEOUT * math.floor((t_read - last[n]) / TIMEOUT)
                coming = firsts[n][nxt[n]] if nxt[n] < len(firsts[n]) else math.inf
                rec.quiet(n, tick if tick < coming else last[n])
        rec.fuse(t_read)
    rec.finish()
    w.close()
    times = [t for t, _ in nav.steps]
    assert times == sorted(times)  # first-byte order, as the batch run feeds them
    # released sooner than the fixed hold, mostly: at most the time a #20 is on its line (40 ms) after it
    held = np.array([c - t for t, c in nav.steps])
    assert np.median(held) < FUSE_DELAY / 2
    with Capture(tmp_path / "live.mcap") as c:
        live = c.solutions("kf")
        batch = navigator.run("kf", list(c.frames()))
    assert len(live) > 300 and len(batch) == len(live)
    np.testing.assert_array_equal(batch["t"], live["t"])
    np.testing.assert_allclose(batch["lat"], live["lat"], atol=1e-12)
    np.testing.assert_allclose(batch["lon"], live["lon"], atol=1e-12)
    np.testing.assert_allclose(batch["heading"], live["heading"], atol=1e-9)


def test_the_logger_without_a_can_input_fuses_as_the_batch_run_does(tmp_path):
    """``navhil log --method kf --can-out`` on ptys at the rig's rates: /nav/* equal to the batch run over
    the capture, and each solution's VP1 on the output bus with its values."""
    ports = {name: logger.Port(tmp_path / name) for name in logger.FLAGS}
    out = tmp_path / "drive.mcap"
    streams = {name: logger.stream(name, 46.0, 52.0) for name in logger.FLAGS}
    try:
        with SlcanHub(2) as bus_out:
            proc = logger.start_logger(ports, out, "--method", "kf",
                                       "--can-out", f"slcan:{bus_out.paths[0]}@500000")
            time.sleep(3.0)  # python-can's slcan waits 2 s after opening before it opens the channel
            listener = bus_out.bus(1)
            got: list = []
            t0, writers = logger.write_streams(ports, streams)
            listening = threading.Thread(target=logger._listen, args=(listener, t0 + 7.0, got))
            listening.start()
            for wr in writers:
                wr.join(15)
            listening.join(15)
            rc, err = logger.stop_logger(proc)
            listener.shutdown()
    finally:
        for p in ports.values():
            p.close()
    assert rc == 0, err
    with Capture(out) as c:
        nav = c.solutions("kf")
        batch = navigator.run("kf", list(c.frames()))
    assert len(nav) >= 60 and len(batch) == len(nav)
    np.testing.assert_allclose(batch["lat"], nav["lat"], atol=1e-9)
    np.testing.assert_allclose(batch["lon"], nav["lon"], atol=1e-9)
    np.testing.assert_allclose(batch["heading"], nav["heading"], atol=1e-6)
    vp1 = [f for m in got for f in j1939.Decoder().feed_message(m) if f.kind == "VP1"]
    assert len(nav) - 5 <= len(vp1) <= len(nav)
    np.testing.assert_allclose([f.lat for f in vp1], nav["lat"][:len(vp1)], atol=math.radians(2e-7))
