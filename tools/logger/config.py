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

Fusion settings beyond the method (docs/logger.md, "Wheel speed, IMU noise and mount"):

```toml
[imu]
noise = "auto"               # identified at every standstill; "imu440" (the datasheet's, default), or
# noise = {accel_vrw_m_s_sqrt_h = 0.3, gyro_arw_deg_sqrt_h = 1.0}   # the unit's own figures
[odometer]                   # where an -odo method finds the vehicle's speed on the --can bus
source = "ccvs1"             # J1939 CCVS1 (default); "dbc" (with dbc, message, signal) or "obd2"
dbc = "car.dbc"              # relative to this file's folder
message = "WheelSpeeds"
signal = "VehicleSpeed"
unit = "km/h"                # only when the DBC gives none (km/h, kph, m/s, mph)
request = true               # obd2: send the PID 0x0D request on 0x7DF (false: another tester asks)
request_hz = 5.0             # obd2: how often
[mount]                      # the vehicle's forward axis in body axes (the NHC from the start)
pitch_deg = 0.0
yaw_deg = 0.0
state = "drive.navhil-state.json"   # the estimate saved at the end of a run, used by the next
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

from drivers import registry, speed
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
IMU_KEYS = {**SENSOR_KEYS, "noise": (str, dict)}
ODOMETER_KEYS = {"source": (str,), "dbc": (str,), "message": (str,), "signal": (str,), "unit": (str,),
                 "request": (bool,), "request_hz": NUMBER}
MOUNT_KEYS = {"pitch_deg": NUMBER, "yaw_deg": NUMBER, "state": (str,)}
IMU_NOISE = ("auto", "imu440")
# [imu] noise = {...}: the white noise (required) and the in-run bias (optional), in datasheet units
NOISE_FIGURES = {"accel_vrw_m_s_sqrt_h": True, "gyro_arw_deg_sqrt_h": True, "accel_bias_mg": False,
                 "gyro_bias_deg_h": False}
FUSION_TABLES = {"odometer": ODOMETER_KEYS, "mount": MOUNT_KEYS}
# keys whose value must be a finite number above 0
POSITIVE = {"duration", "baud", "rate_hz", "split_size", "split_duration", "keep_free", "status_every",
            "request_hz"}
FINITE = {"declination_deg", "pitch_deg", "yaw_deg"}


class ConfigError(UserError):
    """A configuration file that cannot be used as written."""


def _type_name(types: tuple[type, ...]) -> str:
    if types == (str, dict):
        return "a string or a table"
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
    tables = {k: raw.pop(k) for k in (*SENSORS, "can", *FUSION_TABLES) if k in raw}
    cfg = _check(raw, TOP, where)
    for name, table in tables.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{where}[{name}] must be a table")
        keys = {"can": CAN_KEYS, "imu": IMU_KEYS, **FUSION_TABLES}.get(name, SENSOR_KEYS)
        cfg[name] = _check(table, keys, f"{where}[{name}] ")
    if "mounting" in cfg:
        cfg["mounting"] = _rotation(cfg["mounting"], where)
    if "live" in cfg:
        _live_check(lambda: parse_address(cfg["live"], f"{where}live"))
    if "noise" in cfg.get("imu", {}):
        cfg["imu"]["noise"] = _noise(cfg["imu"]["noise"], f"{where}[imu] ")
    if "mount" in cfg and ("pitch_deg" in cfg["mount"]) != ("yaw_deg" in cfg["mount"]):
        raise ConfigError(f"{where}[mount] needs both pitch_deg and yaw_deg (the vehicle's forward axis in "
                          "body axes), or neither")
    if "odometer" in cfg:
        speed_source(cfg, path)  # a DBC that does not load, a message or signal not in it: refused now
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


def speed_source(cfg: Mapping[str, Any], path: str | Path | None) -> speed.SpeedSource:
    """The speed source of the file's ``[odometer]`` (CCVS1 without one); a DBC named relative to the
    file's folder."""
    where = f"{path}: [odometer] " if path is not None else "[odometer] "
    table = cfg.get("odometer", {})
    if table.get("source", "ccvs1") != "obd2" and ({"request", "request_hz"} & set(table)):
        raise ConfigError(f"{where}request and request_hz are for source = \"obd2\"")
    if table.get("source", "ccvs1") != "dbc" and ({"dbc", "message", "signal", "unit"} & set(table)):
        raise ConfigError(f"{where}dbc, message, signal and unit are for source = \"dbc\"")
    try:
        return speed.make(table, Path(path).parent if path is not None else None)
    except speed.SpeedSourceError as e:
        raise ConfigError(f"{where}{e}") from None


def _noise(value: Any, where: str) -> str | dict[str, float]:
    """``[imu] noise``: "auto", "imu440" or a table of figures (``NOISE_FIGURES``, finite above 0)."""
    if isinstance(value, str):
        if value not in IMU_NOISE:
            raise ConfigError(f"{where}noise must be one of {', '.join(IMU_NOISE)} or a table of figures "
                              f"({', '.join(NOISE_FIGURES)}), not {value!r}")
        return value
    for k, v in value.items():
        if k not in NOISE_FIGURES:
            raise ConfigError(f"{where}noise: unknown figure {k!r} (known: {', '.join(NOISE_FIGURES)})")
        if isinstance(v, bool) or not isinstance(v, NUMBER) or not in_range(v, 0.0):
            raise ConfigError(f"{where}noise: {k} must be a finite number above 0, not {v!r}")
    missing = [k for k, needed in NOISE_FIGURES.items() if needed and k not in value]
    if missing:
        raise ConfigError(f"{where}noise: missing {', '.join(missing)}")
    return {k: float(v) for k, v in value.items()}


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
