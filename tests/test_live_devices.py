"""The simulated devices live over pty pairs, as the logger sees hardware: ping, configure, and read the
stream with the drivers' port reader and decoders."""


import os
import select
import time

import numpy as np
import pytest

from drivers import imu440, kvh, ports, superstar2
from drivers.frames import GpsFrame, HeadingFrame, ImuFrame
from firmware_sim import live
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from hil.vserial import PtyPair

SCENARIO = scenario_from_dict({
    "start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
    "segments": [{"kind": "standstill", "duration": 50}, {"kind": "accelerate", "speed": 10.0},
                 {"kind": "cruise", "duration": 20}]})
DRIVE = drive(SCENARIO, seed=4)


class Host:
    """The logger's side of one port: reads on the simulation clock, decodes, collects frames."""

    def __init__(self, path, baud, decoder, rig):
        self.port = ports.open_serial(path, baud, timeout=0.02)
        self.reader = ports.TimedReader(self.port, baud, clock=rig.sim_time)
        self.speed = rig.speed
        self.decoder = decoder

    def read_for(self, seconds, until=None):
        """Frames that arrive in the next ``seconds`` (wall s), stopping early once ``until(frame)``."""
        got = []
        for data, t in self.reader.chunks(self.reader.clock() + seconds * self.speed):
            new = self.decoder.feed(data, t)
            got += new
            if until is not None and any(until(f) for f in new):
                break
        return got

    def send(self, data):
        self.port.write(data)


@pytest.fixture
def rig_on_pty(request):
    name, speed = request.param
    with PtyPair() as pty:
        rig = live.start({name: DRIVE.rig()[name]}, {name: pty.master}, speed=speed)
        try:
            yield pty, rig
        finally:
            rig.stop()


def _sample_of(f):
    """Which simulated sample an S1 packet carries."""
    (k,) = np.flatnonzero(np.all(np.abs(DRIVE.imu.accel - f.accel) < 1e-9, axis=1)
                          & np.all(np.abs(DRIVE.imu.gyro - f.gyro) < 1e-12, axis=1))
    return k


@pytest.mark.parametrize("rig_on_pty", [("imu440", 1.0)], indirect=True)
def test_imu_ping_configure_stream(rig_on_pty):
    pty, rig = rig_on_pty
    h = Host(pty.path, 115200, imu440.Decoder(115200), rig)
    before = [f for f in h.read_for(0.5) if isinstance(f, ImuFrame)]
    assert len(before) >= 40
    h.send(b"UUPK")
    got = h.read_for(1.0, until=lambda f: f.kind == "PK")
    assert any(f.kind == "PK" for f in got)
    # the worked example of docs/devices.md#worked-examples: divider 10, continuous S1
    h.send(bytes.fromhex("5555534609020001000A00035331CAAC"))
    got = h.read_for(1.0, until=lambda f: f.kind == "SF")
    got += h.read_for(1.0)
    kinds = [f.kind for f in got]
    assert got[kinds.index("SF")].fields == {"ids": (1, 3)}
    # after the reply, every tenth sample (at most one packet was already on its way at 100 Hz)
    after = [_sample_of(f) for f in got[kinds.index("SF") + 1:] if isinstance(f, ImuFrame)][1:]
    assert len(after) >= 7 and set(np.diff(after)) == {10}
    assert h.decoder.stats.checksum_errors == 0
    # every S1 is its sample (counter = sample index until the rate change), on time
    for f in before:
        np.testing.assert_allclose(f.accel, DRIVE.imu.accel[f.seq], atol=1e-9)
    late = np.array([f.t - DRIVE.imu.t[f.seq] for f in before])
    assert np.median(np.abs(late)) < 0.02


@pytest.mark.parametrize("rig_on_pty", [("superstar2", 8.0)], indirect=True)
def test_gps_request_and_rate_change(rig_on_pty):
    pty, rig = rig_on_pty
    h = Host(pty.path, 19200, superstar2.Decoder(19200), rig)
    first = [f for f in h.read_for(0.3) if isinstance(f, GpsFrame)]
    assert len(first) >= 1
    h.send(superstar2.packet(0x94, b"\x02"))  # #20 every 2 s
    got = h.read_for(1.0, until=lambda f: f.kind == "ss2-126")
    assert got[-1].fields["data"][:2] == bytes([20, 0])
    fixes = [f for f in h.read_for(1.0) if isinstance(f, GpsFrame)]
    assert len(fixes) >= 3 and set(np.diff([f.utc for f in fixes])) == {2.0}
    assert h.decoder.stats.checksum_errors == 0


@pytest.mark.parametrize("rig_on_pty", [("kvh", 2.4)], indirect=True)
def test_compass_rate_command(rig_on_pty):
    pty, rig = rig_on_pty
    h = Host(pty.path, 4800, kvh.Decoder(4800, replies=True), rig)
    ten_hz = [f for f in h.read_for(0.5) if isinstance(f, HeadingFrame)]
    assert len(ten_hz) >= 7
    h.send(b"=r,60\r")
    got = h.read_for(1.0, until=lambda f: f.kind == ">")
    assert got[-1].kind == ">"
    one_hz = [f for f in h.read_for(1.7) if isinstance(f, HeadingFrame)]
    assert 3 <= len(one_hz) <= 5
    np.testing.assert_allclose(np.diff([f.t for f in one_hz]), 1.0, atol=0.1)
    k = np.round(np.array([f.t for f in one_hz]) * 10).astype(int)
    np.testing.assert_allclose([f.heading for f in one_hz], DRIVE.compass.heading[k], atol=1e-3)


def test_device_on_a_serial_path_answers_a_host_on_the_other_side():
    # the device opens a path with pyserial (as it would a USB adapter); the host holds the pty master
    with PtyPair() as pty:
        with live.start({"kvh": DRIVE.rig()["kvh"]}, {"kvh": pty.path}, speed=2.0) as rig:
            dec = kvh.Decoder(4800, replies=True)
            got = []
            deadline = rig.t0 + 1.5
            sent = False
            while time.monotonic() < deadline:
                ready, _, _ = select.select([pty.master], [], [], 0.05)
                if ready:
                    got += dec.feed(os.read(pty.master, 4096), rig.sim_time())
                if not sent and len(got) >= 3:
                    os.write(pty.master, b"=t,1\r")
                    sent = True
    kinds = [f.kind for f in got]
    assert "HDM" in kinds and ">" in kinds and "%" in kinds[kinds.index(">"):]
    assert dec.stats.checksum_errors == 0
