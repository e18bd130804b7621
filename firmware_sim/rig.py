"""The simulated rig on pty ports: a pty per device, reached through a stable symlink ``DIR/<device>``
(``DIR/imu440``, ``DIR/superstar2``, ``DIR/kvh``), made at once so that a logger can open them before the
devices run; the devices themselves run in processes of their own (``firmware_sim.live``) from any point
of their drive. A mistake in what was asked (a folder that is a file, a start outside the drive, a speed
the lines cannot carry) is a ``LiveError``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from hil.vserial import PtyPair

if TYPE_CHECKING:
    from firmware_sim.devices import Schedule, SimDevice
    from firmware_sim.live import LiveRig
    from firmware_sim.streams import Drive


class LiveError(Exception):
    """A simulated rig that cannot run as asked (one line)."""


RIG = ("imu440", "superstar2", "kvh")  # the devices of a simulated rig (drivers.registry names)


def check_ports_dir(folder: Path) -> None:
    """LiveError when ``folder``, where the port links go, exists and is not a folder."""
    if folder.exists() and not folder.is_dir():
        raise LiveError(f"--ports-dir {folder} is not a directory")


def check_live(d: Drive, speed: float, start: float) -> float:
    """The seconds of drive ``d`` left from ``start`` (s); LiveError when ``start`` is outside the drive
    or a device's line cannot carry its stream at ``speed``."""
    end = float(d.truth["t"][-1])
    if not speed > 0:
        raise LiveError("--speed must be positive")
    if not 0 <= start < end:
        raise LiveError(f"--start must be within the drive (0 to {end:.0f} s)")
    for name, use in d.metadata["line"].items():
        if use["worst"] * speed > 1:
            raise LiveError(f"at --speed {speed:g} {name}'s packets need {use['worst'] * speed:.0%} of "
                            f"its {d.devices[name]['baud']} baud line")
    return end - start


class LiveSim:
    """A pty port per device, reached through a symlink ``ports_dir/<device>``, made at once so that a
    logger can open them before the devices run; ``run`` starts a drive's devices on them, ``close``
    stops them and removes the links. A context manager."""

    def __init__(self, ports_dir: Path, names: tuple[str, ...] = RIG) -> None:
        self.rig: LiveRig | None = None
        self._ptys: dict[str, PtyPair] = {}
        self.paths: dict[str, Path] = {}
        try:
            check_ports_dir(ports_dir)
            try:
                ports_dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise LiveError(f"cannot make --ports-dir {ports_dir}: {e.strerror}") from None
            for name in names:
                self._ptys[name] = PtyPair()
                self.paths[name] = _link(ports_dir / name, self._ptys[name].path)
        except BaseException:
            self.close()
            raise

    def tty(self, name: str) -> str:
        """The pty slave that ``paths[name]`` points to."""
        return self._ptys[name].path

    def run(self, d: Drive, speed: float = 1.0, start: float = 0.0, lead: float = 0.1) -> LiveRig:
        """Start ``d``'s devices (a forked process each), simulation time 0 = ``start`` s into the drive,
        ``lead`` s from now, until the drive's end."""
        from firmware_sim import live

        seconds = check_live(d, speed, start)
        devices = {name: _From(dev, start) for name, dev in d.rig().items()}
        targets = {name: pty.master for name, pty in self._ptys.items()}
        self.rig = live.start(devices, targets, speed, until=seconds, lead=lead)
        return self.rig

    def close(self) -> None:
        if self.rig is not None:
            self.rig.stop()
        for name, path in self.paths.items():
            if path.is_symlink() and os.readlink(path) == self._ptys[name].path:
                path.unlink()
        for pty in self._ptys.values():
            pty.close()

    def __enter__(self) -> LiveSim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _link(path: Path, target: str) -> Path:
    """``path`` -> ``target``, replacing an older link there (never a file that is not a link)."""
    if path.exists() and not path.is_symlink():
        raise LiveError(f"{path} exists and is not a symlink: give another --ports-dir")
    tmp = path.with_name(path.name + ".new")
    try:
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(target)
        os.replace(tmp, path)
    except OSError as e:
        raise LiveError(f"cannot make the port link {path}: {e.strerror}") from None
    return path


class _From:
    """A simulated device whose clock starts ``offset`` s into its drive: simulation time t is the
    device's t + offset (``firmware_sim.live.serve`` runs every device from its time 0)."""

    def __init__(self, device: SimDevice, offset: float) -> None:
        self.device, self.offset = device, offset

    @property
    def baud(self) -> int:
        return self.device.baud

    def output(self, t0: float, t1: float) -> Schedule:
        return [(t - self.offset, data) for t, data in self.device.output(t0 + self.offset, t1 + self.offset)]

    def handle(self, data: bytes, t: float) -> bytes:
        return self.device.handle(data, t + self.offset)

    def line_busy(self, t: float, data: bytes) -> None:
        self.device.line_busy(t + self.offset, data)
