"""Every subcommand, run as ``navhil`` runs it (``tools.cli.main``), with random and hostile arguments and
files: no traceback, an exit code the README promises (0, 1, 2, 130), done within a bound, and no
process or thread left behind. The options are taken from the parser itself, so a new option or command
is fuzzed without editing this file."""

from __future__ import annotations

import argparse
import contextlib
import io
import signal
import threading
import time
from pathlib import Path

import psutil
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tools.cli import build_parser, main

BOUND = 40.0  # s one run may take: every hostile argument must be refused long before this
# Commands whose valid arguments start work that lasts (a drive in real time, a cluster, ports held
# until SIGINT): they are given at least one hostile value, which must stop them before that work.
LASTING = {"demo", "log", "hil-test", "batch", "simulate", "replay"}
BAD_NUMBERS = ["nan", "inf", "-inf", "-1", "0", "-0", "1e999", "abc", "", "0x10", "9" * 30, "1,5", " 3"]
TEXT = ["", "-", "--", "nope", "kf,nope", ":", "a=b", "imu440=", "=x", "udp_multicast:239.0.0.1",
        "virtual:", "slcan:", "é", "../../..", "*", "{}", "kf", "imu440=5", "suburban"]


class Slow(BaseException):
    """The run outlasted BOUND."""


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser([])
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


COMMANDS = _subcommands()


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """Hostile files, and one small good capture to damage."""
    from firmware_sim.streams import drive
    from tools.capture.simulated import write_capture

    d = tmp_path_factory.mktemp("hostile")
    good = d / "good.mcap"
    write_capture(drive("suburban", seed=0, duration=8.0), good)
    data = good.read_bytes()
    out = {"good": good, "dir": d / "folder", "missing": d / "missing.mcap", "proc": Path("/proc/x"),
           "null": Path("/dev/null")}
    out["dir"].mkdir()
    for name, content in {"empty.mcap": b"", "random.bin": bytes(range(256)) * 40,
                          "nonutf8.toml": b"[imu]\nport = '\xff\xfe'\n", "text.csv": b"a,b\nnan,inf\n1,\n",
                          "cut.mcap.part": data[: len(data) // 2],
                          "flipped.mcap": data[: len(data) // 2] + bytes([data[len(data) // 2] ^ 4])
                          + data[len(data) // 2 + 1:],
                          "magic.mcap": data[:8], "bad.toml": b"[imu\nport=",
                          "zero.toml": b"[imu]\nbaud = 0\n"}.items():
        (d / name).write_bytes(content)
        out[name] = d / name
    return out


def _value(draw: st.DrawFn, action: argparse.Action, files: dict[str, Path], out_dir: Path,
           hostile: bool) -> str:
    kind = getattr(action.type, "__name__", None)
    dest = action.dest
    if action.choices:
        return draw(st.sampled_from([*map(str, action.choices), "nope"]))
    if kind in ("int", "float") or dest in ("duration", "seconds", "speed", "outage_length", "timeout"):
        return draw(st.sampled_from(BAD_NUMBERS) if hostile else
                    st.one_of(st.sampled_from(BAD_NUMBERS), st.sampled_from(["1", "0.5", "3"])))
    names = [k for k in files if hostile is False or k != "good"]
    if dest in ("output", "out", "plots", "table", "ports_dir"):
        fresh = out_dir / f"out-{draw(st.integers(0, 10**6))}.mcap"
        return str(draw(st.sampled_from([fresh, *(files[k] for k in names)])))
    return draw(st.one_of(st.sampled_from([str(files[k]) for k in names]), st.sampled_from(TEXT),
                          st.text(st.characters(blacklist_characters="\x00"), max_size=12)))
    # (an argument of a real command line never holds a NUL: execve cannot pass one)


@st.composite
def invocations(draw: st.DrawFn, files: dict[str, Path], out_dir: Path) -> list[str]:
    name = draw(st.sampled_from(sorted(COMMANDS)))
    parser = COMMANDS[name]
    actions = [a for a in parser._actions if not isinstance(a, argparse._HelpAction)]
    positionals = [a for a in actions if not a.option_strings]
    options = [a for a in actions if a.option_strings]
    hostile = name in LASTING
    argv = [name]
    for a in positionals:
        if a.nargs in ("?", "*") and draw(st.booleans()):
            continue
        argv.append(_value(draw, a, files, out_dir, hostile))
    chosen = draw(st.lists(st.sampled_from(options), min_size=1 if hostile else 0, max_size=4, unique_by=id))
    if hostile and not any(getattr(a.type, "__name__", None) in ("int", "float") for a in chosen):
        numeric = [a for a in options if getattr(a.type, "__name__", None) in ("int", "float")]
        chosen.append(draw(st.sampled_from(numeric)))
    for a in chosen:
        argv.append(a.option_strings[-1])
        if a.nargs != 0:
            argv.append(_value(draw, a, files, out_dir, hostile))
    return argv


def _alarm(*_: object) -> None:
    raise Slow


def run_once(argv: list[str]) -> tuple[int, str]:
    """``main(argv)`` in this process: (exit code, stderr); signal handlers put back afterwards."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGALRM)}
    err, out = io.StringIO(), io.StringIO()
    signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, BOUND)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                code = main(argv)
            except SystemExit as e:  # argparse's own usage errors
                code = e.code if isinstance(e.code, int) else 2
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        for s, h in saved.items():
            signal.signal(s, h)
    return code, err.getvalue()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow])
@given(data=st.data())
def test_no_subcommand_ends_in_a_traceback(files: dict[str, Path], tmp_path: Path,
                                           data: st.DataObject) -> None:
    argv = data.draw(invocations(files, tmp_path))
    threads = set(threading.enumerate())
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    t0 = time.monotonic()
    try:
        code, err = run_once(argv)
    except Slow:
        pytest.fail(f"navhil {' '.join(map(repr, argv))} ran past {BOUND:.0f} s")
    assert "Traceback" not in err and "Exception ignored" not in err, f"navhil {argv!r}:\n{err}"
    assert code in (0, 1, 2, 130), f"navhil {argv!r}: exit {code}\n{err}"
    deadline = t0 + BOUND
    while time.monotonic() < deadline:  # a child or thread may take a moment to go
        left = {p for p in psutil.Process().children(recursive=True) if p.pid not in before}
        extra = [t for t in threading.enumerate() if t not in threads and t.is_alive() and not t.daemon]
        if not left and not extra:
            break
        time.sleep(0.1)
    assert not left, f"navhil {argv!r} left processes {[p.cmdline() for p in left]}"
    assert not extra, f"navhil {argv!r} left threads {extra}"
