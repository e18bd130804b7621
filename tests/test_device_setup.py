"""The setup tables: their commands are the documented bytes, the simulated firmware's answers pass
their reply tests (and a device set otherwise fails them), and the baud search walks the usual rates
over a line that carries bytes only at the device's own rate."""

from __future__ import annotations

import random

import pytest

from drivers import registry, superstar2
from drivers.imu440.setup import rate_divider as imu_divider
from drivers.kvh.setup import messages_per_minute as kvh_messages_per_minute
from drivers.superstar2.setup import ack as _ss2_ack
from drivers.superstar2.setup import interval as ss2_interval
from firmware_sim.devices import Imu440, Kvh, SimDevice, Superstar2
from firmware_sim.segments import scenario_from_dict
from firmware_sim.streams import drive
from tools.logger.device_setup import Command, bauds_to_try, probe, set_up

PLANS = {name: registry.get(name).plan for name in ("imu440", "superstar2", "kvh")}

DRIVE = drive(scenario_from_dict({"start": {"lat": 31.9, "lon": 118.8, "height": 15.0, "heading": 45.0},
                                  "segments": [{"kind": "standstill", "duration": 20}]}), seed=2)


def answers(device: SimDevice, cmd: Command, t: float = 1.0) -> list[bool | None]:
    """The reply tests' verdicts on each frame of the firmware's answer to ``cmd``."""
    plan = PLANS[device.name]
    reply = device.handle(cmd.data, t)
    return [cmd.reply(f) for f in plan.decoder(device.baud).feed(reply)]


def test_commands_are_the_documented_bytes():
    # the worked examples of docs/devices.md#worked-examples: the framed ping, #20 requested at 1 Hz, SF
    # divider 10 + S1
    assert PLANS["imu440"].ping.data == bytes.fromhex("55 55 50 4B 00 9E F4")
    assert PLANS["superstar2"].configure(1.0)[0].data == bytes.fromhex("01 94 6B 00 00 01")
    assert PLANS["imu440"].configure(10.0)[0].data == bytes.fromhex("5555534609020001000A00035331CAAC")
    assert [c.data for c in PLANS["kvh"].configure(10.0)] == [b"=t,0\r", b"=r,600\r"]
    assert PLANS["superstar2"].configure(0.5)[0].data[3:5] == b"\x01\x02"  # one data byte: every 2 s


def test_the_firmware_answers_each_command_as_expected_and_ends_up_configured():
    imu = Imu440(DRIVE.imu, {1: 4, 3: int.from_bytes(b"S2", "big")})  # 25 Hz S2 at power-up
    gps = Superstar2(DRIVE.gps, DRIVE.utc0, outputs={})
    compass = Kvh(DRIVE.compass, rate=60, output="kvh")
    for dev, rate in ((imu, 100.0), (gps, 1.0), (compass, 10.0)):
        plan = PLANS[dev.name]
        assert True in answers(dev, plan.ping), dev.name
        for cmd in plan.configure(rate):
            verdicts = answers(dev, cmd)
            assert True in verdicts and False not in verdicts, (dev.name, cmd.what)
    assert (imu.divider, imu.packet_type) == (1, "S1")
    assert gps.outputs == {20: 1}
    assert (compass.rate, compass.output_type) == (600, "nmea")


def test_a_device_set_otherwise_fails_the_read_back_and_refusals_are_refusals():
    imu = Imu440(DRIVE.imu)  # at the rig's 100 Hz
    read_back = PLANS["imu440"].configure(10.0)[1]
    assert answers(imu, read_back) == [False]
    gps = Superstar2(DRIVE.gps, DRIVE.utc0)
    request_33 = Command("request #33", PLANS["superstar2"].configure(1.0)[0].data, _ss2_ack(33))
    assert answers(gps, request_33) == [None]  # the ACK names #20: not about #33
    not_here = Command("request #33", superstar2.encode(superstar2.request(33)), _ss2_ack(33))
    assert answers(gps, not_here) == [False]  # the simulated receiver has no #33


@pytest.mark.parametrize(("rate", "ok"), [(100.0, 1), (10.0, 10), (2.0, 50), (30.0, None), (200.0, None)])
def test_imu_rates(rate, ok):
    if ok is None:
        with pytest.raises(ValueError, match="IMU-440 runs at"):
            imu_divider(rate)
    else:
        assert imu_divider(rate) == ok


def test_gps_and_compass_rates():
    assert ss2_interval(1.0) == b"" and ss2_interval(0.2) == b"\x05"
    for bad in (2.0, 0.3, 1 / 90):
        with pytest.raises(ValueError):
            ss2_interval(bad)
    assert [kvh_messages_per_minute(r) for r in (0.1, 1.0, 10.0)] == [6, 60, 600]
    for bad in (0.0, 20.0, 0.013):
        with pytest.raises(ValueError):
            kvh_messages_per_minute(bad)


def test_bauds_tried_configured_first_then_the_usual_order():
    assert bauds_to_try(PLANS["imu440"], 115200) == [115200, 38400, 57600, 19200, 9600]
    assert bauds_to_try(PLANS["kvh"], 9600) == [9600, 4800]
    assert bauds_to_try(PLANS["superstar2"], 2400)[0] == 2400


class Line:
    """The host's end of a serial line to simulated firmware, on simulated time: each read takes
    ``step`` s; bytes cross only when both ends are at the device's baud (a UART at another rate reads
    noise, here random bytes of the same number)."""

    def __init__(self, device: SimDevice | None, step: float = 0.01) -> None:
        self.device, self.step = device, step
        self.t, self.baud = 0.0, 0
        self.sent: list[tuple[int, bytes]] = []
        self._pending = b""
        self._rng = random.Random(5)

    def clock(self) -> float:
        return self.t

    def set_baud(self, baud: int) -> None:
        self.baud = baud

    def _cross(self, data: bytes) -> bytes:
        if self.device is not None and self.baud == self.device.baud:
            return data
        return self._rng.randbytes(len(data))

    def send(self, data: bytes) -> None:
        self.sent.append((self.baud, data))
        if self.device is not None:
            self._pending += self.device.handle(self._cross(data), self.t)

    def read(self) -> tuple[bytes, float]:
        t0, self.t = self.t, self.t + self.step
        data = self._pending
        self._pending = b""
        if self.device is not None:
            data += b"".join(b for _, b in self.device.output(t0, self.t))
        return (self._cross(data) if data else b""), t0


def test_set_up_finds_the_device_at_its_rate_and_configures_it():
    imu = Imu440(DRIVE.imu, {2: 1, 1: 0})  # 19200 baud (code 1), quiet (divider 0) at power-up
    line = Line(imu)
    result = set_up(line, PLANS["imu440"], 115200, 10.0)
    assert (result.state, result.baud, result.configured) == ("answered", 19200, True)
    assert [b for b, _ in line.sent][:4] == [115200, 38400, 57600, 19200]  # the ping at each rate, in order
    assert (imu.divider, imu.packet_type) == (10, "S1")
    assert "answered at 19200 baud (configured 115200)" in result.summary(115200)


def test_silent_port_is_tried_at_every_rate_and_left_at_the_configured_one():
    line = Line(None)
    result = set_up(line, PLANS["kvh"], 9600, 10.0)
    assert result.state == "silent" and result.baud == 9600 and line.baud == 9600
    assert [b for b, _ in line.sent] == [9600, 4800]
    assert "no answer and no valid packets" in result.summary(9600)


def test_a_unit_that_streams_but_does_not_listen_is_found_streaming():
    compass = Kvh(DRIVE.compass)

    class Deaf(Line):
        def send(self, data: bytes) -> None:
            self.sent.append((self.baud, data))  # its receive line is cut

    line = Deaf(compass)
    assert probe(line, PLANS["kvh"], 4800) == "streaming"
    result = set_up(line, PLANS["kvh"], 4800, 10.0)
    assert result.state == "streaming" and not result.configured and len(line.sent) == 2
