"""Where the vehicle's speed comes from on the CAN bus (``[odometer]`` in rig.toml, ``drivers.speed``): J1939
CCVS1, a signal of the car's own DBC, or OBD-II PID 0x0D. ``navhil evaluate --config`` fuses the one named;
a DBC that does not parse, or a message or signal not in it, is one line and exit 2 for ``evaluate`` and
for ``navhil log`` before any port is opened; OBD-II is read and asked for in its real frame layout."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import threading
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from drivers import j1939, speed
from drivers.frames import MessageFrame
from firmware_sim.streams import drive
from hil.canlink import SlcanHub
from tests.recorder_feed import play
from tools.capture.codecs import can_message
from tools.capture.reader import Capture
from tools.capture.simulated import write_capture
from tools.capture.writer import CaptureWriter
from tools.logger.recorder import Recorder, make_navigator

ROOT = Path(__file__).resolve().parents[1]
CAR_DBC = """VERSION ""

NS_ :

BS_:

BU_: ABS

BO_ 496 WheelSpeeds: 8 ABS
 SG_ VehicleSpeed : 0|16@1+ (0.01,0) [0|655.33] "km/h" Vector__XXX
 SG_ Counter : 16|4@1+ (1,0) [0|15] "" Vector__XXX
"""
OUTAGE = "200"  # s: the scale factor is learned by then (the car drives off at about 45 s)


def cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def ccvs1_speeds(bus: list[tuple[float, can.Message]]) -> list[tuple[float, float | None]]:
    dec = j1939.Decoder()
    return [(t, f.fields["wheel_speed"]) for t, m in bus for f in dec.feed_message(m)
            if type(f) is MessageFrame and f.kind == "CCVS1"]


@pytest.fixture(scope="module")
def car(tmp_path_factory):
    """The simulated suburban drive twice: as ``navhil simulate`` writes it (CCVS1 on the bus), and with
    the same wheel speed sent as a car's ABS sends it, a signal of its DBC, in place of CCVS1."""
    folder = tmp_path_factory.mktemp("car")
    (folder / "car.dbc").write_text(CAR_DBC)
    db = cantools.database.load_string(CAR_DBC)
    msg = db.get_message_by_name("WheelSpeeds")
    d = drive("suburban", seed=1, duration=300)
    frames = [(t, can.Message(arbitration_id=msg.frame_id, is_extended_id=False, timestamp=t,
                              data=msg.encode({"VehicleSpeed": min(v * 3.6, 655.33), "Counter": i % 16})))
              for i, (t, v) in enumerate(ccvs1_speeds(d.bus)) if v is not None]
    j1939_path = write_capture(d, folder / "j1939.mcap")
    car_path = write_capture(dataclasses.replace(d, bus=frames), folder / "car.mcap")
    rig = folder / "rig.toml"
    rig.write_text('[odometer]\nsource = "dbc"\ndbc = "car.dbc"\nmessage = "WheelSpeeds"\n'
                   'signal = "VehicleSpeed"\n')
    return folder, j1939_path, car_path, rig


def mean(r: subprocess.CompletedProcess) -> dict:
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)["mean"]


def test_evaluate_fuses_the_speed_signal_the_rig_names_in_its_dbc(car) -> None:
    _, j1939_path, car_path, rig = car
    with Capture(car_path) as c:  # the car's bus carries no CCVS1, only its own message
        assert not any(type(f) is MessageFrame and f.kind == "CCVS1" for f in c.frames(["can"]))
    methods = ("--methods", "kf-nhc,kf-nhc-odo", "--outages", OUTAGE, "--json")
    truck = mean(cli("evaluate", str(j1939_path), *methods))
    dbc = mean(cli("evaluate", str(car_path), *methods, "--config", str(rig)))
    assert dbc["kf-nhc"] == truck["kf-nhc"]  # the same drive
    assert dbc["kf-nhc-odo"]["rms"] < 0.5 * dbc["kf-nhc"]["rms"]  # the speed reached the filter
    assert abs(dbc["kf-nhc-odo"]["rms"] - truck["kf-nhc-odo"]["rms"]) < 0.1 * truck["kf-nhc-odo"]["rms"] + 0.2
    # without the rig's file the default source, CCVS1, is not on this bus: one line
    r = cli("evaluate", str(car_path), "--methods", "kf-nhc-odo", "--outages", OUTAGE)
    assert r.returncode == 2 and "CCVS1" in r.stderr and len(r.stderr.strip().splitlines()) == 1


DBC_TABLE = 'source = "dbc"\ndbc = "{}"\nmessage = "{}"\nsignal = "{}"\n'


@pytest.mark.parametrize("table, expected", [
    (DBC_TABLE.format("broken.dbc", "WheelSpeeds", "VehicleSpeed"), "does not parse"),
    (DBC_TABLE.format("car.dbc", "Brakes", "VehicleSpeed"), "no message 'Brakes'"),
    (DBC_TABLE.format("car.dbc", "WheelSpeeds", "Speed"), "no signal 'Speed'"),
    (DBC_TABLE.format("missing.dbc", "WheelSpeeds", "VehicleSpeed"), "cannot read"),
    ('source = "dbc"\ndbc = "car.dbc"\n', "needs message, signal"),
    ('source = "canopen"\n', "source must be one of"),
])
def test_a_speed_source_that_cannot_be_used_is_one_line_before_any_port(car, tmp_path: Path, table: str,
                                                                         expected: str) -> None:
    _, j1939_path, _, _ = car
    (tmp_path / "car.dbc").write_text(CAR_DBC)
    (tmp_path / "broken.dbc").write_text('VERSION ""\nBO_ four-ninety-six WheelSpeeds: eight ABS\n')
    rig = tmp_path / "rig.toml"
    rig.write_text("[odometer]\n" + table)
    r = cli("evaluate", str(j1939_path), "--methods", "kf-nhc-odo", "--outages", OUTAGE, "--config", str(rig))
    assert r.returncode == 2 and expected in r.stderr, r.stderr
    assert r.stderr.startswith("navhil evaluate: ") and len(r.stderr.strip().splitlines()) == 1
    # the logger: the same line, before the port (which does not exist) is tried
    r = cli("log", "--config", str(rig), "--imu", str(tmp_path / "no-such-port"), "-o",
            str(tmp_path / "drive.mcap"), "--method", "kf-nhc-odo", timeout=120)
    assert r.returncode == 2 and expected in r.stderr and "no-such-port" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.glob("drive*"))


def test_obd2_vehicle_speed_in_its_real_frame_layout() -> None:
    src = speed.Obd2Speed()
    req = src.request()  # ISO 15765-4 functional request, 11-bit: length 2, service 01, PID 0D, padding
    assert (req.arbitration_id, req.is_extended_id, bytes(req.data)) == (0x7DF, False,
                                                                       bytes.fromhex("02010D5555555555"))
    answer = can.Message(arbitration_id=0x7E8, is_extended_id=False, timestamp=12.5,
                         data=bytes.fromhex("03410D3CAAAAAAAA"))  # the engine ECU: 0x3C = 60 km/h
    (f,) = src.frames(answer, ())
    assert f.t == 12.5 and f.kind == speed.SPEED_KIND and f.fields["wheel_speed"] == pytest.approx(60 / 3.6)
    assert bytes(speed.response(60, t=12.5).data) == bytes(answer.data)
    second_ecu = can.Message(arbitration_id=0x7E9, is_extended_id=False, data=bytes.fromhex("03410D00"))
    assert src.frames(second_ecu, ())[0].fields["wheel_speed"] == 0.0
    for other in ("03410C1AF8AAAAAA",  # PID 0x0C, engine speed
                  "037F010DAAAAAAAA",  # a negative response
                  "10140D3CAAAAAAAA"):  # a first frame of a multi-frame answer
        assert src.frames(can.Message(arbitration_id=0x7E8, is_extended_id=False,
                                      data=bytes.fromhex(other)), ()) == []
    assert src.frames(can.Message(arbitration_id=0x7DF, is_extended_id=False, data=req.data), ()) == []
    assert src.frames(can.Message(arbitration_id=0x7E8, is_extended_id=True, data=answer.data), ()) == []


def test_the_live_recorder_fuses_obd2_answers_and_not_ccvs1(tmp_path: Path) -> None:
    """The recorder's step functions with the OBD-II source: a drive whose bus answers PID 0x0D at 5 Hz
    beside CCVS1 that is 5 % off; the aid takes the OBD-II speed (its scale factor comes out near the
    true one, not 5 % off) and the CCVS1 frames still go into the capture."""
    d = drive("suburban", seed=1, duration=150)
    truth_k = d.metadata["odometer"]["scale_factor"]
    bus = []
    for t, v in ccvs1_speeds(d.bus)[::2]:  # 5 Hz of answers, 1 km/h each
        if v is not None:
            bus.append((t + 0.001, speed.response(min(round(v * 3.6 / (1 + truth_k)), 255), t=t + 0.001)))
    off = [(t, j1939.encode(MessageFrame("j1939:0x0b", "CCVS1", t, {"wheel_speed": v * 1.05})))
           for t, v in ccvs1_speeds(d.bus) if v is not None]
    w = CaptureWriter(tmp_path / "obd2.mcap", {"source": "test"})
    rec = Recorder(w, {n: d.devices[n]["baud"] for n in d.streams}, make_navigator("kf-nhc-odo"),
                   speed_source=speed.Obd2Speed())
    play(rec, d, sorted(bus + off, key=lambda e: e[0]))
    w.close()
    aid = rec.navigator.parts.corrector.odometer
    assert aid.accepted["kf1"] > 100
    assert abs(aid.estimator.scale_factor) < 0.01  # the answers hold the true speed, to 1 km/h
    with Capture(tmp_path / "obd2.mcap") as c:
        assert sum(1 for f in c.frames(["can"]) if type(f) is MessageFrame and f.kind == "CCVS1") == len(off)
        (line,) = [m for _, m in c.decoded("/diagnostics") if m.name == "fusion/odometer"]
    assert json.loads(line.message)["source"].startswith("OBD-II")


def test_a_speed_signal_that_jumps_or_stops_is_refused_counted_and_navigation_goes_on(tmp_path: Path) -> None:
    """The live recorder with a faulty CCVS1: 40 % fast for 4 s (a wheel on ice), frozen at one value for
    10 s through a braking and a turn (a sender that hangs), zero for 5 s at speed (a dead sensor). The
    filter refuses them, ``/diagnostics`` counts them as they come, and the solution stays with the truth."""
    from fusion.earth import radii

    d = drive("suburban", seed=1, duration=260)
    jump, frozen, dead = (150.0, 154.0), (168.0, 178.0), (200.0, 205.0)
    held = None
    bus = []
    for t, v in ccvs1_speeds(d.bus):
        if v is not None and jump[0] <= t < jump[1]:
            v *= 1.4
        elif frozen[0] <= t < frozen[1]:
            held = v if held is None else held
            v = held
        elif dead[0] <= t < dead[1]:
            v = 0.0
        bus.append((t, j1939.encode(MessageFrame("j1939:0x0b", "CCVS1", t, {"wheel_speed": v}))))
    w = CaptureWriter(tmp_path / "faults.mcap", {"source": "test"})
    rec = Recorder(w, {n: d.devices[n]["baud"] for n in d.streams}, make_navigator("kf-nhc-odo"))
    play(rec, d, bus)
    w.close()
    aid = rec.navigator.parts.corrector.odometer
    assert aid.estimator.ready
    assert aid.rejected["kf1"] >= 40  # most of the 40 fast readings and of the frozen ones
    assert aid.zero_while_moving >= 45  # the 50 dead readings at speed
    with Capture(tmp_path / "faults.mcap") as c:
        faults = [json.loads(m.message) for _, m in c.decoded("/diagnostics")
                  if m.name == "fusion/odometer/faults"]
        (last,) = [json.loads(m.message) for _, m in c.decoded("/diagnostics") if m.name == "fusion/odometer"]
        nav = c.solutions("nav")
    assert len(faults) >= 3  # told as they came: the jump, the frozen stretch, the dead one
    assert sum(f["refused"] for f in faults) <= last["rejected"]["kf1"] + last["zero_while_moving"]
    assert any(f["zero_while_moving"] > 0 for f in faults)
    assert last["rejected"] == aid.rejected and last["zero_while_moving"] == aid.zero_while_moving
    assert nav["t"][-1] > 255.0  # navigation went on to the end
    truth = d.truth
    after = nav["t"] > jump[0]
    lat = np.interp(nav["t"][after], truth["t"], truth["lat"])
    lon = np.interp(nav["t"][after], truth["t"], truth["lon"])
    rm, rn = radii(float(lat[0]))
    err = np.hypot((nav["lat"][after] - lat) * rm, (nav["lon"][after] - lon) * rn * np.cos(lat))
    assert err.max() < 15.0  # with GPS up: the receiver's own error, not a wheel speed's


def test_the_logger_asks_for_the_obd2_speed_and_records_the_answers(tmp_path: Path) -> None:
    """``source = "obd2"``: ``navhil log --can`` sends the PID 0x0D request on 0x7DF at ``request_hz`` from
    its CAN port; an engine ECU on the same bus (an slcan hub) answers on 0x7E8, and the answers are on
    ``/can/raw``, where the OBD-II source reads the speed back."""
    rig = tmp_path / "rig.toml"
    rig.write_text('[odometer]\nsource = "obd2"\nrequest_hz = 10.0\n')
    requests: list[bytes] = []
    stop = threading.Event()
    with SlcanHub(2) as hub:
        ecu = can.Bus(**hub.bus_kwargs(1))

        def answer() -> None:
            while not stop.is_set():
                m = ecu.recv(0.1)
                if m is not None and m.arbitration_id == 0x7DF and not m.is_extended_id:
                    requests.append(bytes(m.data))
                    ecu.send(speed.response(40))

        t = threading.Thread(target=answer, daemon=True)
        t.start()
        try:
            r = cli("log", "--can", f"slcan:{hub.paths[0]}@500000", "--config", str(rig), "-o",
                    str(tmp_path / "obd2.mcap"), "--method", "none", "--quiet", "--duration", "4",
                    timeout=120)
        finally:
            stop.set()
            t.join(5)
            ecu.shutdown()
    assert r.returncode == 0, r.stderr
    assert 20 <= len(requests) <= 80  # 10 a second over the 4 s recorded, with set-up around them
    assert set(requests) == {bytes.fromhex("02010D5555555555")}
    with Capture(tmp_path / "obd2.mcap") as c:
        found = [f for t, data in c.raw("can") for f in speed.Obd2Speed().frames(can_message(t, data), ())]
        assert c.metadata["fusion"]["odometer"].startswith("OBD-II")
    assert len(found) >= 20 and all(f.fields["wheel_speed"] == pytest.approx(40 / 3.6) for f in found)
