"""A fourth serial device is one registry line: a fake thermometer, defined in this module (its decoder,
encoder and set-up plan), registered with ``registry.register`` and nothing else, is accepted by the
logger's configuration, set up and recorded by a real logging session on a real pty, re-decoded from its
capture, and its raw dump timed by convert at its declared rate."""

from __future__ import annotations

import os
import select
import threading
import time

import pytest

from drivers import registry
from drivers.frames import Frame, MessageFrame
from drivers.setup import Command, Plan
from drivers.stream import BAD, NEED_MORE, StreamDecoder
from hil.vserial import PtyPair
from tools.capture.convert import convert
from tools.capture.reader import Capture
from tools.errors import UserError
from tools.logger import config as log_config
from tools.logger.recorder import PortSpec, Session, record

NAME = "thermo"
BAUD = 9600
RATE = 5.0  # Hz: one $TMP line every 0.2 s


def _sentence(body: str) -> bytes:
    check = 0
    for b in body.encode():
        check ^= b
    return f"${body}*{check:02X}\r\n".encode()


class Decoder(StreamDecoder):
    """``$TMP,<celsius>*hh`` readings and the ``$ACK*hh`` answer to a ping, as message frames."""

    device = NAME
    skips_line_ends = True

    def _find_start(self, buf: bytearray, i: int) -> int:
        return buf.find(b"$", i)

    def _read(self, buf: bytearray, i: int, t: float | None) -> tuple[int, Frame | None]:
        end = buf.find(b"\r\n", i)
        if end < 0:
            return (NEED_MORE, None) if len(buf) - i < 40 else (BAD, None)
        line = bytes(buf[i:end])
        n = end + 2 - i
        if line[-3:-2] != b"*" or _sentence(line[1:-3].decode("latin-1")) != bytes(buf[i:end + 2]):
            self.stats.checksum_errors += 1
            return BAD, None
        kind, *fields = line[1:-3].decode().split(",")
        if kind == "TMP":
            return n, MessageFrame(NAME, "TMP", t, {"celsius": float(fields[0])})
        if kind == "ACK":
            return n, MessageFrame(NAME, "ACK", t, {})
        return n, None


def encode(frame: Frame) -> bytes:
    assert isinstance(frame, MessageFrame)
    if frame.kind == "TMP":
        return _sentence(f"TMP,{frame.fields['celsius']:.1f}")
    return _sentence(frame.kind)


def check_rate(rate_hz: float) -> None:
    if rate_hz != RATE:
        raise ValueError(f"the thermometer sends at {RATE:g} Hz only, not {rate_hz:g}")


def _acked(f: Frame) -> bool | None:
    return True if f.kind == "ACK" else None


PLAN = Plan(NAME, (BAUD,), 0.5, Command("ping (PNG)", _sentence("PNG"), _acked), lambda rate_hz: [], Decoder)


@pytest.fixture
def thermo():
    """The one registry line, and out again afterwards."""
    device = registry.register(registry.Device(
        NAME, __name__, BAUD, "a fake thermometer ($TMP lines)", RATE, "thermometer", MessageFrame, __name__,
        registry.ByRate(RATE, "reading")))
    yield device
    registry.unregister(NAME)
    assert NAME not in registry.DEVICES


def run_thermometer(fd: int, stop: threading.Event) -> None:
    """The device: a reading every 1 / RATE s, and an ACK to every ping."""
    next_t, k, buf = time.monotonic(), 0, b""
    while not stop.is_set():
        ready, _, _ = select.select([fd], [], [], 0.02)
        if ready:
            try:
                buf += os.read(fd, 256)
            except OSError:
                return
            while _sentence("PNG") in buf:
                buf = buf.replace(_sentence("PNG"), b"", 1)
                os.write(fd, _sentence("ACK"))
        if time.monotonic() >= next_t:
            os.write(fd, _sentence(f"TMP,{20.0 + 0.1 * k:.1f}"))
            k += 1
            next_t += 1.0 / RATE


def test_the_log_config_takes_its_table(thermo, tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text('[thermometer]\nport = "/dev/ttyUSB7"\nbaud = 9600\nrate_hz = 5.0\n')
    assert log_config.load(cfg)["thermometer"] == {"port": "/dev/ttyUSB7", "baud": 9600, "rate_hz": 5.0}
    assert log_config.SENSORS["thermometer"] == NAME and log_config.FLAGS[NAME] == "thermometer"
    with pytest.raises(ValueError, match="5 Hz only"):
        thermo.check_rate(2.0)


def test_a_logging_session_sets_it_up_records_and_decodes_it(thermo, tmp_path):
    stop = threading.Event()
    lines: list[str] = []
    with PtyPair() as pty:
        device_stop = threading.Event()
        dev = threading.Thread(target=run_thermometer, args=(pty.master, device_stop), daemon=True)
        dev.start()
        try:
            session = Session(tmp_path / "t.mcap", {NAME: PortSpec(pty.path, BAUD, RATE)}, duration=3.0)
            path = record(session, stop, lines.append)
        finally:
            device_stop.set()
            dev.join(5)
    assert any(ln.startswith(f"{NAME}: answered at {BAUD} baud; configured") for ln in lines), lines
    with Capture(path) as c:
        assert c.devices[NAME]["setup"]["state"] == "answered"
        raw = b"".join(data for _, data in c.raw(NAME))
        frames = [f for f in c.frames([NAME]) if f.kind == "TMP"]
    assert raw.count(b"$TMP,") >= 5
    assert len(frames) == raw.count(b"$TMP,")  # every reading recorded is decoded again from the capture
    assert frames[0].fields["celsius"] == pytest.approx(20.0, abs=5.0)


def test_convert_times_a_raw_dump_by_its_declared_rate(thermo, tmp_path):
    dump = tmp_path / "thermo.bin"
    dump.write_bytes(b"".join(_sentence(f"TMP,{21.0 + k / 10:.1f}") for k in range(10)))
    out = tmp_path / "t.mcap"
    convert([], out, [(NAME, dump)])
    with Capture(out) as c:
        frames = [f for f in c.frames([NAME]) if f.kind == "TMP"]
        assert "one reading every 0.2 s" in c.devices[NAME]["time"]
    assert [f.fields["celsius"] for f in frames] == pytest.approx([21.0 + k / 10 for k in range(10)])
    assert [f.t for f in frames] == pytest.approx([k / RATE for k in range(10)], abs=1e-6)


def test_a_device_without_plan_or_dump_timing_is_one_line_where_it_is_needed(tmp_path):
    registry.register(registry.Device("bare", __name__, BAUD, "no plan, no dump timing", table="bare"))
    try:
        with pytest.raises(registry.NotSupported, match="bare: the registry gives no set-up plan"):
            _ = registry.get("bare").plan
        registry.get("bare").check_rate(3.0)  # nothing configures it: any rate stands
        dump = tmp_path / "bare.bin"
        dump.write_bytes(_sentence("TMP,1.0"))
        with pytest.raises(UserError, match="--rate places the dumps of imu440 and kvh only, not bare"):
            convert([], tmp_path / "b.mcap", [("bare", dump)], rates={"bare": 5.0})
    finally:
        registry.unregister("bare")
