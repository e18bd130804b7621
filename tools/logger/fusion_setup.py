"""What the rig's configuration file adds to the logger's live fusion beyond its method: where the vehicle's
speed comes from on the bus (``[odometer]``), the IMU's noise (``[imu] noise``) and the vehicle's mount
(``[mount]``, and the estimate an earlier run saved in its state file). docs/logger.md, "Wheel speed, IMU
noise and mount".

The mount state file (``[mount] state``, by default ``NAME.navhil-state.json`` beside the output
``NAME.mcap``) is JSON: the vehicle's forward axis in body axes the run ended with
(``vehicle_mount_deg``: pitch, yaw), how many fixes of its own drive it rests on (``samples``), and what
it is valid for: the IMU mounting (``mounting``, C_s^b rows or null) and the mount given in the file
(``given_deg`` or null). The next run starts from it while those two are unchanged; a file that does not
read, or that was saved for another mounting or under another given mount, is set aside with one line (the
installation changed) and the given mount, if any, is used.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from drivers import speed
from tools.capture.atomic import write_atomic
from tools.errors import UserError
from tools.logger import config as log_config

STATE_SUFFIX = ".navhil-state.json"


def state_path(output: Path) -> Path:
    """The default mount state file of an output ``NAME.mcap``: ``NAME.navhil-state.json`` beside it."""
    return output.with_name(output.stem + STATE_SUFFIX)


@dataclass
class FusionSetup:
    """The fusion settings of a session beyond its method. ``obd2_request_hz``: send the OBD-II speed
    request on the CAN input this often (None: do not); ``mount_deg``: the mount the navigator starts
    from and where it came from (``mount_from``: "config", the state file's path, or None)."""

    speed: speed.SpeedSource
    imu_noise: str | dict[str, float] = "imu440"
    obd2_request_hz: float | None = None
    given_deg: tuple[float, float] | None = None
    mount_deg: tuple[float, float] | None = None
    mount_from: str | None = None
    state: Path | None = None
    mounting: list[list[float]] | None = None
    notes: tuple[str, ...] = ()  # lines for the user (a state file set aside, where the mount came from)

    def metadata(self) -> dict[str, Any]:
        """What the capture's ``navhil`` record says of these settings (``vehicle_mount_deg`` is what
        ``navhil evaluate`` starts the same navigator from)."""
        out: dict[str, Any] = {"odometer": self.speed.describe(), "imu_noise": self.imu_noise,
                               "mount_from": self.mount_from}
        if self.mount_deg is not None:
            out["vehicle_mount_deg"] = list(self.mount_deg)
        return out


def from_config(path: str | Path | None, output: Path, mounting: list[list[float]] | None) -> FusionSetup:
    """The settings of the configuration file at ``path`` (None: the defaults) for a run writing
    ``output`` with IMU ``mounting``; the file's errors are ``ConfigError`` (one line)."""
    cfg = log_config.load(path) if path is not None else {}
    source = log_config.speed_source(cfg, path)
    odo = cfg.get("odometer", {})
    hz = None
    if isinstance(source, speed.Obd2Speed) and odo.get("request", True):
        hz = float(odo.get("request_hz", 5.0))
    mount = cfg.get("mount", {})
    given = (float(mount["pitch_deg"]), float(mount["yaw_deg"])) if "pitch_deg" in mount else None
    state = Path(mount["state"]) if "state" in mount else state_path(output)
    if "state" in mount and path is not None and not state.is_absolute():
        state = Path(path).parent / state
    setup = FusionSetup(source, cfg.get("imu", {}).get("noise", "imu440"), hz, given, given,
                        "config" if given is not None else None, state, mounting)
    saved, note = read_state(state, mounting, given)
    notes = [note] if note else []
    if saved is not None:
        setup.mount_deg, setup.mount_from = saved, str(state)
        notes.append(f"vehicle mount from {state} (the previous run's estimate): pitch {saved[0]:.2f}, "
                     f"yaw {saved[1]:.2f} deg")
    elif given is not None:
        notes.append(f"vehicle mount from the configuration: pitch {given[0]:.2f}, yaw {given[1]:.2f} deg")
    setup.notes = tuple(notes)
    return setup


def read_state(path: Path, mounting: list[list[float]] | None, given: tuple[float, float] | None
               ) -> tuple[tuple[float, float] | None, str | None]:
    """The mount a state file holds, if it is valid for this ``mounting`` and ``given`` mount, and a
    line to tell when one was set aside."""
    if not path.exists():
        return None, None
    try:
        state = json.loads(path.read_text())
        pitch, yaw = (float(x) for x in state["vehicle_mount_deg"])
        if not (math.isfinite(pitch) and math.isfinite(yaw)):
            raise ValueError("not finite")
    except (OSError, ValueError, KeyError, TypeError) as e:
        return None, f"mount state {path} set aside: it does not read ({type(e).__name__})"
    if state.get("mounting") != mounting:
        return None, f"mount state {path} set aside: saved for another IMU mounting"
    saved_given = state.get("given_deg")
    if given is not None and (None if saved_given is None else tuple(float(x) for x in saved_given)) != given:
        return None, f"mount state {path} set aside: saved under another [mount] than the configuration's"
    return (pitch, yaw), None


def navigator_with(navigator: Any, setup: FusionSetup) -> Any:
    """``navigator`` (a ``fusion.navigator.Navigator``, already warm) made anew with the setup's IMU noise
    and vehicle mount, or itself when they change nothing."""
    from fusion.kf import ImuNoise  # numba: loaded only when the logger fuses
    from fusion.navigator import Navigator

    config = navigator.config
    fields: dict[str, Any] = {}
    if setup.mount_deg is not None:
        fields["vehicle_mount"] = (math.radians(setup.mount_deg[0]), math.radians(setup.mount_deg[1]))
    if setup.imu_noise == "auto":
        fields["imu_noise_auto"] = True
    elif isinstance(setup.imu_noise, dict):
        f = setup.imu_noise
        noise: dict[str, float] = {"accel_vrw": f["accel_vrw_m_s_sqrt_h"] / 60.0,
                                   "gyro_arw": math.radians(f["gyro_arw_deg_sqrt_h"]) / 60.0}
        if "accel_bias_mg" in f:
            noise["accel_bias_sigma"] = f["accel_bias_mg"] * 1e-3 * 9.80665
        if "gyro_bias_deg_h" in f:
            noise["gyro_bias_sigma"] = math.radians(f["gyro_bias_deg_h"]) / 3600.0
        fields["imu"] = dataclasses.replace(ImuNoise(), **noise)
    if not fields:
        return navigator
    return Navigator(navigator.method, dataclasses.replace(config, **fields))


def save_state(setup: FusionSetup, navigator: Any, capture: Path) -> str | None:
    """The navigator's mount estimate into the state file, for the next run; a line saying what was
    saved, or None when the method estimates no mount. A write that fails is told, never raised."""
    fit = getattr(getattr(getattr(navigator, "parts", None), "corrector", None), "mount_fit", None)
    if fit is None or fit.angles is None or setup.state is None:
        return None
    pitch, yaw = (math.degrees(a) for a in fit.angles)
    state = {"vehicle_mount_deg": [pitch, yaw], "samples": fit.samples, "mounting": setup.mounting,
             "given_deg": None if setup.given_deg is None else list(setup.given_deg),
             "capture": str(capture), "saved_utc": datetime.now(UTC).isoformat(timespec="seconds")}
    try:
        write_atomic(setup.state, json.dumps(state, indent=1) + "\n")
    except (OSError, UserError) as e:
        return f"cannot save the mount state {setup.state}: {getattr(e, 'strerror', None) or e}"
    return (f"saved the vehicle mount (pitch {pitch:.2f}, yaw {yaw:.2f} deg, {fit.samples} fixes of this "
            f"drive) to {setup.state}")
