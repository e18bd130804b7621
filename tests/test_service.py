"""The logger as a systemd service: the shipped unit file parses (``systemd-analyze verify`` where it is
installed, and always as an INI file), its ExecStart is a command line ``navhil log`` takes, and the
logger run from a rig's TOML file as the service runs it finishes its current part on SIGTERM, keeps its
status lines to the spacing asked, and writes its status file."""

from __future__ import annotations

import configparser
import json
import shlex
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_logger import (
    FLAGS,
    ROOT,
    ports,  # noqa: F401  (a fixture)
    stop_logger,
    stream,
    wait_drained,
    wait_open,
    write_streams,
)
from tools.capture.reader import Capture
from tools.cli import build_parser
from tools.logger import config as log_config

UNIT = ROOT / "tools" / "logger" / "navhil-log.service"
TABLES = {"imu440": "imu", "superstar2": "gps", "kvh": "compass"}


def _unit() -> configparser.ConfigParser:
    cp = configparser.ConfigParser(interpolation=None, strict=True)
    cp.optionxform = str  # systemd's keys are case-sensitive
    cp.read_string(UNIT.read_text())
    return cp


def test_the_unit_file_reads_and_its_exec_start_is_a_navhil_log_command_line():
    cp = _unit()
    svc = cp["Service"]
    assert svc["Restart"] == "on-failure" and svc["KillSignal"] == "SIGTERM"
    assert svc["RestartPreventExitStatus"] == "2"  # a bad configuration is not restarted in a loop
    argv = shlex.split(svc["ExecStart"])
    assert Path(argv[0]).name == "navhil" and argv[1] == "log"
    args = build_parser().parse_args(argv[1:])  # every option is one navhil log takes
    assert args.config == Path("/etc/navhil/rig.toml") and args.status_every == 60.0
    assert args.status_file == Path("/run/navhil/status.json")
    assert svc["RuntimeDirectory"] == "navhil"  # where the status file goes
    assert cp["Install"]["WantedBy"] == "multi-user.target"


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verifies_the_unit(tmp_path):
    # verify checks that the program exists: this checkout's navhil stands in for /opt/navhil's
    navhil = Path(sys.executable).with_name("navhil")
    if not navhil.exists():
        pytest.skip(f"no navhil script beside {sys.executable}")
    unit = tmp_path / UNIT.name
    argv = shlex.split(_unit()["Service"]["ExecStart"])
    unit.write_text(UNIT.read_text().replace(argv[0], str(navhil)))
    r = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    unit.write_text(UNIT.read_text().replace("Restart=on-failure", "Restart=sometimes")
                    .replace(argv[0], str(navhil)))
    r = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=120)
    assert "sometimes" in r.stderr  # the check above can fail: a bad value is reported


def test_the_service_command_line_finishes_its_part_on_sigterm(ports, tmp_path):  # noqa: F811
    status = tmp_path / "status.json"
    rig = tmp_path / "rig.toml"
    tables = "".join(f'[{TABLES[n]}]\nport = "{p.link}"\n' for n, p in ports.items())
    rig.write_text(f'output = "{tmp_path / "day" / "drive.mcap"}"\nmethod = "none"\nsetup = false\n'
                   f'split_duration = 2.0\nkeep_free = 0.001\nstatus_every = 60.0\n'
                   f'status_file = "{status}"\n{tables}')
    log_config.load(rig)  # the keys of the example are the file's
    (tmp_path / "day").mkdir()
    argv = shlex.split(_unit()["Service"]["ExecStart"])[1:]
    argv[argv.index("--config") + 1] = str(rig)
    argv = [a for a in argv if a not in ("--status-file", "/run/navhil/status.json")]  # from rig.toml
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    wait_open(proc, [p.pty.path for p in ports.values()])
    _, writers = write_streams(ports, {name: stream(name, 0.0, 5.0) for name in FLAGS})
    for w in writers:
        w.join(30)
    for p in ports.values():
        wait_drained(p)
    rc, err = stop_logger(proc, signal.SIGTERM)
    assert rc == 0, err
    parts = sorted((tmp_path / "day").iterdir())
    assert len(parts) >= 2 and all(p.name.endswith(".mcap") for p in parts), parts  # no .part left
    with Capture(parts[-1]) as c:
        assert c.complete and c.records("log")[0]["part"]["last"]
    assert " Hz" not in err  # one status line a minute: none in these seconds
    final = json.loads(status.read_text())
    assert final["state"] == "stopped" and final["file"] == str(parts[-1])
