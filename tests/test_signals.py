"""Signals and leftovers, the way a user meets them: real ``navhil`` processes stopped by SIGTERM, SIGHUP
(an SSH session lost, its terminal gone) or SIGKILL, and what each leaves behind; bad arguments refused
in one line before any port is touched.

SIGTERM and SIGHUP mean what Ctrl-C means: the logger finishes its capture, a batch command removes its
half-written output. A logger killed before it recorded anything leaves a ``.part`` with no message,
which the next run removes (one with messages is refused: ``navhil recover`` can save them).
"""

from __future__ import annotations

import fcntl
import os
import select
import signal
import subprocess
import time
from pathlib import Path

import pytest

from firmware_sim.streams import drive
from hil.vserial import PtyPair
from tests.test_logger import (
    NAVHIL,
    ROOT,
    Port,
    start_logger,
    stop_logger,
    stream,
    wait_drained,
    write_streams,
)
from tools.capture.reader import Capture
from tools.capture.writer import CaptureWriter
from tools.cli import build_parser
from tools.cli.commands.log import session_from
from tools.errors import UserError
from tools.logger import config as log_config

SIGNAL_TIMEOUT = 60.0  # s a command may take to wind up after a signal on a loaded machine


def _wait_for(ready, timeout: float, what: str, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if ready():
            return
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"ended (exit {proc.returncode}) before {what}: {proc.communicate()}")
        time.sleep(0.01)
    raise AssertionError(f"no {what} in {timeout:g} s")


def _recorded_imu(out: Path, chunks: list[bytes]) -> None:
    """``out`` is a finished capture holding every byte that was sent."""
    assert out.exists() and not out.with_name(out.name + ".part").exists()
    with Capture(out) as c:
        assert c.complete
        assert b"".join(d for _, d in c.raw("imu440")) == b"".join(chunks)


# -- the logger ----------------------------------------------------------------------------------------

def test_sighup_finishes_the_capture_as_sigint_does(tmp_path):
    port = Port(tmp_path / "imu440")
    out = tmp_path / "drive.mcap"
    times, chunks = stream("imu440", 0.0, 3.0)
    try:
        proc = start_logger({"imu440": port}, out, "--method", "none", "--no-setup")
        _, writers = write_streams({"imu440": port}, {"imu440": (times, chunks)})
        writers[0].join(20)
        wait_drained(port)
        rc, err = stop_logger(proc, signal.SIGHUP)
    finally:
        port.close()
    assert rc == 0, err
    assert f"wrote {out}" in err and "Traceback" not in err
    _recorded_imu(out, chunks)


def test_a_lost_terminal_costs_the_console_not_the_capture(tmp_path):
    """The logger runs on a terminal (a pty) that goes away, as when an SSH connection drops: its status
    lines then fail (EIO) and SIGHUP follows. The capture is finished all the same."""
    port = Port(tmp_path / "imu440")
    terminal = PtyPair()
    out = tmp_path / "drive.mcap"
    times, chunks = stream("imu440", 0.0, 3.0)
    try:
        proc = subprocess.Popen([*NAVHIL, "log", "--imu", str(port.link), "--no-setup", "--method", "none",
                                 "-o", str(out)], cwd=ROOT, stdin=subprocess.DEVNULL, stdout=terminal.slave,
                                stderr=terminal.slave)
        os.close(terminal.slave)
        part = out.with_name(out.name + ".part")
        _wait_for(part.exists, SIGNAL_TIMEOUT, "capture", proc)
        _, writers = write_streams({"imu440": port}, {"imu440": (times, chunks)})
        writers[0].join(20)
        wait_drained(port)
        os.close(terminal.master)  # the terminal is gone: the logger's next status line fails
        time.sleep(2.5)  # status lines come once a second
        assert proc.poll() is None  # still recording
        proc.send_signal(signal.SIGHUP)
        rc = proc.wait(SIGNAL_TIMEOUT)
    finally:
        port.close()
        if proc.poll() is None:
            proc.kill()
    assert rc == 0
    _recorded_imu(out, chunks)


def test_a_logger_killed_before_it_recorded_does_not_block_the_next_run(tmp_path):
    """Killed in set-up (its device never answers): the ``.part`` it leaves holds no message, so the
    next run with the same output removes it, says so in one line, and records."""
    silent = PtyPair()  # no device behind it
    out = tmp_path / "drive.mcap"
    part = out.with_name(out.name + ".part")
    try:
        proc = subprocess.Popen([*NAVHIL, "log", "--imu", silent.path, "--method", "none", "-o", str(out)],
                                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        _wait_for(part.exists, 120.0, "capture", proc)
        proc.kill()
        proc.wait(SIGNAL_TIMEOUT)
        assert part.exists() and not out.exists()
        r = _log_for_a_second(silent.path, out)
    finally:
        silent.close()
    assert r.returncode == 0, r.stderr
    assert [ln for ln in r.stderr.splitlines() if "removed" in ln] == [
        f"navhil log: removed {part}: left by a logger stopped before it recorded anything"]
    with Capture(out) as c:
        assert c.complete
    assert not part.exists()


def _log_for_a_second(port: str, out: Path) -> subprocess.CompletedProcess:
    """``navhil log`` of one port as it is (no set-up, no fusion) for a second."""
    return subprocess.run([*NAVHIL, "log", "--imu", port, "--no-setup", "--method", "none", "--duration", "1",
                           "-o", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_an_empty_part_is_removed_and_the_run_goes_on(tmp_path):
    silent = PtyPair()
    out = tmp_path / "drive.mcap"
    part = out.with_name(out.name + ".part")
    part.touch()
    try:
        r = _log_for_a_second(silent.path, out)
    finally:
        silent.close()
    assert r.returncode == 0, r.stderr
    assert f"removed {part}" in r.stderr
    assert out.exists() and not part.exists()


def _check(out: Path) -> None:
    args = build_parser(["log"]).parse_args(["log", "--imu", "/dev/null", "-o", str(out)])
    session_from(args, {})


def test_which_parts_are_removed_and_which_are_kept(tmp_path, capsys):
    out = tmp_path / "drive.mcap"
    part = out.with_name(out.name + ".part")
    # an MCAP with its metadata and no message (flushed, then the writer stopped): removed
    w = CaptureWriter(out, {"devices": {"imu440": {"baud": 115200}}}, recoverable=True)
    w.flush()
    w.abandon()
    assert part.stat().st_size > 0
    _check(out)
    assert not part.exists() and "removed" in capsys.readouterr().err
    # the same cut short in the middle of a record: removed
    w = CaptureWriter(out, {"devices": {"imu440": {"baud": 115200}}}, recoverable=True)
    w.flush()
    w.abandon()
    os.truncate(part, part.stat().st_size - 5)
    _check(out)
    assert not part.exists()
    # one message reached the disk: kept for navhil recover
    w = CaptureWriter(out, {"devices": {"imu440": {"baud": 115200}}}, recoverable=True)
    w.raw("imu440", 0.0, b"\x55\x55S1")
    w.flush()
    w.abandon()
    with pytest.raises(UserError, match="navhil recover"):
        _check(out)
    assert part.exists()
    # a part another process holds the write lock on: refused, untouched
    part.write_bytes(b"")
    with open(part, "rb") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        with pytest.raises(UserError, match="being written by another"):
            _check(out)
    assert part.exists()


# -- batch commands --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def dumps(tmp_path_factory) -> dict[str, Path]:
    """The devices' raw dumps of a 25 minute drive: a conversion of several seconds."""
    folder = tmp_path_factory.mktemp("dumps")
    d = drive("suburban", seed=0)
    made = {}
    for name, schedule in d.streams.items():
        made[name] = folder / f"{name}.bin"
        made[name].write_bytes(b"".join(b for _, b in schedule))
    return made


def _interrupt_when_writing(argv: list[str], folder: Path, keep: set[str]) -> subprocess.CompletedProcess:
    """Run ``navhil argv``; once a file of its own in ``folder`` (not in ``keep``) has data, SIGTERM."""
    proc = subprocess.Popen([*NAVHIL, *argv], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)

    def writing() -> bool:
        return any(p.name not in keep and p.is_file() and p.stat().st_size > 0 for p in folder.iterdir())

    try:
        _wait_for(writing, 120.0, "output being written", proc)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=SIGNAL_TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


def test_sigterm_during_convert_leaves_no_output_and_no_temporary(tmp_path, dumps):
    args = [a for name, p in dumps.items() for a in ("--device", f"{name}={p}")]
    r = _interrupt_when_writing(["convert", *args, "--no-progress", "-o", str(tmp_path / "drive.mcap")],
                                tmp_path, set())
    assert r.returncode == 130, r.stderr
    assert r.stderr.strip().splitlines()[-1] == "navhil convert: interrupted" and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_sigterm_during_recover_leaves_no_output_and_no_temporary(tmp_path, dumps):
    source = tmp_path / "drive.mcap"
    args = [a for name, p in dumps.items() for a in ("--device", f"{name}={p}")]
    r = subprocess.run([*NAVHIL, "convert", *args, "--no-progress", "-o", str(source)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    r = _interrupt_when_writing(["recover", str(source), "-o", str(tmp_path / "fixed.mcap")], tmp_path,
                                {source.name})
    assert r.returncode == 130, r.stderr
    assert r.stderr.strip().splitlines()[-1] == "navhil recover: interrupted" and "Traceback" not in r.stderr
    assert [p.name for p in tmp_path.iterdir()] == [source.name]


# -- bad arguments: one line, exit 2, before any port ---------------------------------------------------

@pytest.mark.parametrize(("extra", "words"), [
    (["--duration", "nan"], "--duration: must be a number greater than 0"),
    (["--duration", "inf"], "--duration: must be a number greater than 0"),
    (["--imu-baud", "0"], "--imu-baud: must be a whole number greater than 0"),
    (["--imu-baud", "-9600"], "--imu-baud: must be a whole number greater than 0"),
    (["--imu-baud", "fast"], "--imu-baud: must be a whole number greater than 0"),
    (["--gps", "/dev/null", "--gps-baud", "19200.5"], "--gps-baud: must be a whole number greater than 0"),
    (["-o", "/proc/x.mcap"], "cannot write /proc/x.mcap"),
    (["-o", "{tmp}"], "is a directory"),
    (["-o", "{tmp}/no/such/folder.mcap"], "is not a directory"),
])
def test_bad_log_arguments_are_refused_before_the_device_hears_anything(tmp_path, extra, words):
    device = PtyPair()  # a device that would be pinged and configured
    extra = [a.format(tmp=tmp_path) for a in extra]
    out = ["-o", str(tmp_path / "drive.mcap")] if "-o" not in extra else []
    try:
        r = subprocess.run([*NAVHIL, "log", "--imu", device.path, "--method", "none", *out, *extra],
                           cwd=ROOT, capture_output=True, text=True, timeout=120)
        heard = select.select([device.master], [], [], 0.5)[0]
    finally:
        device.close()
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("navhil log: ") and words in r.stderr, r.stderr
    assert not heard  # no ping, no configuration: nothing was written to the device
    assert list(tmp_path.iterdir()) == []


def test_a_bad_baud_in_the_configuration_is_one_line(tmp_path):
    cfg = tmp_path / "rig.toml"
    cfg.write_text('[imu]\nport = "/dev/null"\nbaud = 0\n')
    with pytest.raises(UserError, match=r"\[imu\] baud must be a finite number above 0, not 0"):
        log_config.load(cfg)


@pytest.mark.parametrize(("argv", "words"), [
    (["simulate", "suburban", "--live", "--ports-dir", "{file}"], "--ports-dir {file} is not a directory"),
    (["simulate", "suburban", "-o", "{tmp}"], "capture {tmp} is a directory"),
    (["simulate", "suburban", "-o", "/proc/x.mcap"], "cannot write /proc/x.mcap"),
    (["demo", "--out", "/proc/x"], "cannot make --out /proc/x"),
    (["demo", "--out", "{file}"], "--out {file} is not a directory"),
])
def test_bad_outputs_are_one_line(tmp_path, argv, words):
    file = tmp_path / "a-file"
    file.write_text("not a folder")
    argv = [a.format(tmp=tmp_path, file=file) for a in argv]
    r = subprocess.run([*NAVHIL, *argv], cwd=ROOT, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "TMPDIR": str(tmp_path)})
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and words.format(tmp=tmp_path, file=file) in r.stderr, r.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["a-file"]  # no port folder, no capture, no temporary
    assert r.stdout == ""


def test_a_stop_whose_interrupt_was_swallowed_still_leaves_no_output(tmp_path):
    """Python drops an exception raised inside ``__del__`` (numba's compiler has such finalizers): a
    SIGTERM landing there must still stop the command before its output gets its final name."""
    from tools.capture.writer import CaptureWriter
    from tools.cli import interrupt_on_stop_signals

    out = tmp_path / "c.mcap"
    with interrupt_on_stop_signals():
        w = CaptureWriter(out, {"source": "test"})
        w.raw("imu440", 0.0, b"\x55\x55")
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)  # the handler runs here, in the main thread
        except KeyboardInterrupt:
            pass  # swallowed, as a finalizer would
        with pytest.raises(KeyboardInterrupt):
            w.close()
    assert list(tmp_path.iterdir()) == []
    w2 = CaptureWriter(out, {"source": "test"})  # the stop is forgotten once the command is over
    assert w2.close() == out and out.exists()
