"""The live view's keys in the logger's configuration file (``live``, ``live_allow_remote``): checked
as the flags are, one line and exit 2 through ``navhil log --config``; merged with the flags, the
command line winning (``tools.logger.config.live_address``)."""

from __future__ import annotations

import subprocess

import pytest

from tests.test_live_view import NAVHIL, ROOT, TIMEOUT
from tools.errors import UserError
from tools.logger.config import ConfigError, live_address, load


@pytest.mark.parametrize(("text", "said"), [
    ('live = "nowhere"', "live 'nowhere': give HOST:PORT"),
    ('live = "127.0.0.1:70000"', "give HOST:PORT"),
    ("live = 8765", "live must be a string"),
    ('live_allow_remote = "yes"', "live_allow_remote must be true or false"),
])
def test_a_bad_live_key_is_one_line_before_any_port(tmp_path, text, said):
    rig = tmp_path / "rig.toml"
    rig.write_text(f'{text}\n[imu]\nport = "{tmp_path}/no-such-port"\n')
    r = subprocess.run([*NAVHIL, "log", "--config", str(rig), "-o", str(tmp_path / "d.mcap")], cwd=ROOT,
                       capture_output=True, text=True, timeout=TIMEOUT)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and said in r.stderr and str(rig) in r.stderr, r.stderr
    assert not list(tmp_path.glob("d.mcap*"))


def test_the_keys_give_the_address_and_the_flags_win(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text('live = "127.0.0.1:9001"\n')
    cfg = load(rig)
    assert live_address(None, False, cfg, rig) == ("127.0.0.1", 9001)
    assert live_address("127.0.0.1:9002", False, cfg, rig) == ("127.0.0.1", 9002)
    assert live_address(None, False, {}) is None
    assert live_address("9003", False, {}) == ("127.0.0.1", 9003)


def test_a_remote_host_needs_allowing_from_the_file_or_the_flag(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text('live = "0.0.0.0:8765"\n')
    cfg = load(rig)
    with pytest.raises(ConfigError, match=r"rig.toml: live 0\.0\.0\.0:8765: .*live_allow_remote = true"):
        live_address(None, False, cfg, rig)
    assert live_address(None, True, cfg, rig) == ("0.0.0.0", 8765)
    rig.write_text('live = "0.0.0.0:8765"\nlive_allow_remote = true\n')
    assert live_address(None, False, load(rig), rig) == ("0.0.0.0", 8765)
    assert live_address("0.0.0.0:1", False, load(rig), rig) == ("0.0.0.0", 1)  # the file allows the flag's


def test_allowing_remote_without_a_view_is_a_mistake(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text("live_allow_remote = true\n")
    with pytest.raises(ConfigError, match="live_allow_remote needs live"):
        live_address(None, False, load(rig), rig)
    with pytest.raises(UserError, match="--live-allow-remote needs --live"):
        live_address(None, True, {})
    assert live_address("127.0.0.1:1", False, load(rig), rig) == ("127.0.0.1", 1)
