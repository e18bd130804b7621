"""The logger's configuration file (TOML): ports, bauds, rates, fusion method, mounting and declination.

```toml
output = "drive.mcap"
duration = 3600.0            # s; none: until SIGINT / SIGTERM
method = "kf"                # or "none"
mounting = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]   # C_s^b, sensor -> body (rows), applied in fusion
declination_deg = -3.5       # magnetic declination at the site, east positive
split_size = 500.0           # MB: a new part NAME-YYYYmmddTHHMMSS-NNN.mcap once a part holds this much
split_duration = 300.0       # s: ... or spans this long, whichever comes first
keep_free = 2.0              # GB: delete this output's oldest complete parts before the disk falls below
status_every = 60.0          # s between status lines on stderr (the journal under systemd)
status_file = "/run/navhil/status.json"   # rewritten each second with the status as one JSON line
live = "127.0.0.1:8765"      # serve the recording to Foxglove while it records (--live)
live_allow_remote = false    # let live serve beyond this machine (--live-allow-remote)

[imu]                        # MEMSIC IMU-440
port = "/dev/ttyUSB0"
baud = 115200
rate_hz = 100.0
[gps]                        # NovAtel Superstar II
port = "/dev/ttyUSB1"
baud = 19200
rate_hz = 1.0
[compass]                    # KVH C100
port = "/dev/ttyUSB2"
baud = 4800
rate_hz = 10.0
[can]
bus = "slcan:/dev/ttyACM0@500000"   # recorded to /can/raw
out = "slcan:/dev/ttyACM1@500000"   # the gateway's J1939 output
```

Every key is optional; command-line options override the file. A file that does not parse (or is not
UTF-8), an unknown key, a value of the wrong type or out of range (a baud, rate or duration that is not
a finite number above 0, a ``live`` that is no ``HOST:PORT``) is one line of ``ConfigError``. ``live_address``
merges the live view's flags with the file's keys and checks them as the flags are checked.

``number_arg`` is the same range check for numbers on the command line (an argparse ``type``), shared by
the commands whose options are seconds, counts or factors.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from drivers import registry
from tools.errors import UserError, in_range
from tools.logger.live_view import check_address, parse_address


class _Tables(Mapping[str, str]):
    """[table] of the file -> drivers.registry name, read from the registry each time (a device
    registered later has its table too)."""

    def _now(self) -> dict[str, str]:
        return {d.table: d.name for d in registry.serial_devices().values() if d.table is not None}

    def __getitem__(self, key: str) -> str:
        return self._now()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._now())

    def __len__(self) -> int:
        return len(self._now())


class _Flags(Mapping[str, str]):
    """drivers.registry name -> its flag (imu440 -> imu: log --imu, --imu-baud)."""

    def __getitem__(self, key: str) -> str:
        table = registry.serial_devices()[key].table
        assert table is not None
        return table

    def __iter__(self) -> Iterator[str]:
        return iter(registry.serial_devices())

    def __len__(self) -> int:
        return len(registry.serial_devices())


SENSORS: Mapping[str, str] = _Tables()
FLAGS: Mapping[str, str] = _Flags()
NUMBER = (int, float)
TOP = {"output": (str,), "duration": NUMBER, "method": (str,), "mounting": (list,),
       "declination_deg": NUMBER, "setup": (bool,), "split_size": NUMBER, "split_duration": NUMBER,
       "keep_free": NUMBER, "status_every": NUMBER, "status_file": (str,), "live": (str,),
       "live_allow_remote": (bool,)}
SENSOR_KEYS = {"port": (str,), "baud": (int,), "rate_hz": NUMBER}
CAN_KEYS = {"bus": (str,), "out": (str,)}
# keys whose value must be a finite number above 0
POSITIVE = {"duration", "baud", "rate_hz", "split_size", "split_duration", "keep_free", "status_every"}
FINITE = {"declination_deg"}


class ConfigError(UserError):
    """A configuration file that cannot be used as written."""


def _type_name(types: tuple[type, ...]) -> str:
    return {str: "a string", int: "an integer", bool: "true or false", list: "a list"}.get(
        types[0], "a number") if types != NUMBER else "a number"


def _check(table: Mapping[str, Any], keys: Mapping[str, tuple[type, ...]], where: str) -> dict[str, Any]:
    out = {}
    for k, v in table.items():
        if k not in keys:
            raise ConfigError(f"{where}unknown key {k!r} (known: {', '.join(keys)})")
        types = keys[k]
        if (isinstance(v, bool) and bool not in types) or not isinstance(v, types):
            raise ConfigError(f"{where}{k} must be {_type_name(types)}, not {v!r}")
        if (k in POSITIVE or k in FINITE) and not in_range(v, 0.0 if k in POSITIVE else None):
            raise ConfigError(f"{where}{k} must be a finite number{' above 0' if k in POSITIVE else ''}, "
                              f"not {v!r}")
        out[k] = v
    return out


def load(path: str | Path) -> dict[str, Any]:
    """The file's settings, checked: top-level keys, and per table (``imu``, ``gps``, ``compass``,
    ``can``) a dict of its keys."""
    path = Path(path)
    try:
        text = path.read_bytes().decode()
    except OSError as e:
        raise ConfigError(f"cannot read {path}: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text (byte {e.start}), so not a TOML file") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    where = f"{path}: "
    tables = {k: raw.pop(k) for k in (*SENSORS, "can") if k in raw}
    cfg = _check(raw, TOP, where)
    for name, table in tables.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{where}[{name}] must be a table")
        cfg[name] = _check(table, CAN_KEYS if name == "can" else SENSOR_KEYS, f"{where}[{name}] ")
    if "mounting" in cfg:
        cfg["mounting"] = _rotation(cfg["mounting"], where)
    if "live" in cfg:
        _live_check(lambda: parse_address(cfg["live"], f"{where}live"))
    return cfg


def _live_check(check: Any) -> Any:
    try:
        return check()
    except ConfigError:
        raise
    except UserError as e:
        raise ConfigError(str(e)) from None


def live_address(flag: str | None, allow_remote: bool, cfg: Mapping[str, Any],
                 config: str | Path | None = None) -> tuple[str, int] | None:
    """The live view's (host, port) from ``--live`` (``flag``; None when not given) and
    ``--live-allow-remote``, else from the file's ``live`` and ``live_allow_remote`` (the command line
    wins); None when neither asks for a view. UserError as for the flags: allowing a remote host
    without a view, a host beyond this machine without allowing it."""
    where = f"{config}: " if config is not None else ""
    allow = allow_remote or bool(cfg.get("live_allow_remote", False))
    if flag is None and "live" not in cfg:
        if allow_remote:
            raise UserError("--live-allow-remote needs --live")
        if allow:
            raise ConfigError(f"{where}live_allow_remote needs live (or --live)")
        return None
    if flag is not None:
        return check_address(flag, allow)
    return _live_check(lambda: check_address(cfg["live"], allow, f"{where}live",
                                             "live_allow_remote = true (or --live-allow-remote)"))


def _rotation(rows: list, where: str) -> list[list[float]]:
    """A 3x3 rotation matrix (orthonormal, determinant +1), rows as lists."""
    bad = ConfigError(f"{where}mounting must be a 3x3 rotation matrix (rows), sensor -> body")
    if len(rows) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in rows):
        raise bad
    if not all(isinstance(x, NUMBER) and not isinstance(x, bool) for r in rows for x in r):
        raise bad
    m = np.array(rows, dtype=float)
    if not np.allclose(m @ m.T, np.eye(3), atol=1e-6) or np.linalg.det(m) < 0:
        raise bad
    return m.tolist()
