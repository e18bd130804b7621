"""The simulated rig on pty ports: a pty per device, reached through a stable symlink ``DIR/<device>``
(``DIR/imu440``, ``DIR/superstar2``, ``DIR/kvh``), made at once so that a logger can open them before the
devices run; the devices themselves run in processes of their own (``firmware_sim.live``) from any point
of their drive. With ``can`` the vehicle's CAN bus too: an slcan adapter end at ``DIR/can``
(``hil.canlink.SlcanHub``; the logger opens it with ``--can slcan:DIR/can@250000``) carrying the drive's
wheel speed (``hil.replay``, on the devices' clock). A mistake in what was asked (a folder that is a
file, a start outside the drive, a speed the lines cannot carry) is a ``LiveError``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

from hil.vserial import PtyPair

if TYPE_CHECKING:
    from firmware_sim.devices import Schedule, SimDevice
    from firmware_sim.live import LiveRig
    from firmware_sim.streams import Drive
    from hil.canlink import SlcanHub
    from hil.replay import Replay


class LiveError(Exception):
    """A simulated rig that cannot run as asked (one line)."""


RIG = ("imu440", "superstar2", "kvh")  # the devices of a simulated rig (drivers.registry names)
CAN = "can"  # the vehicle bus's port link (tools.capture.CAN_DEVICE)
CAN_BITRATE = 250_000  # bit/s: J1939's
CAN_LEAD = 1.0  # s from the start of a run with the bus to simulation time 0: the slcan ends open first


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
    logger can open them before the devices run, and with ``can`` an slcan end of the vehicle bus at
    ``ports_dir/can``; ``run`` starts a drive's devices (and its bus) on them, ``close`` stops them and
    removes the links. A context manager."""

    def __init__(self, ports_dir: Path, names: tuple[str, ...] = RIG, can: bool = False) -> None:
        self.rig: LiveRig | None = None
        self.bus: Replay | None = None
        self._hub: SlcanHub | None = None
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
            if can:
                from hil.canlink import SlcanHub

                self._hub = SlcanHub(2)
                self.paths[CAN] = _link(ports_dir / CAN, self._hub.paths[0])
        except BaseException:
            self.close()
            raise

    def tty(self, name: str) -> str:
        """The pty slave that ``paths[name]`` points to."""
        if name == CAN and self._hub is not None:
            return self._hub.paths[0]
        return self._ptys[name].path

    @property
    def running(self) -> bool:
        """Some device, or the bus, still sends."""
        return (self.rig is not None and self.rig.running) or (self.bus is not None and self.bus.running)

    def run(self, d: Drive, speed: float = 1.0, start: float = 0.0, lead: float = 0.1) -> LiveRig:
        """Start ``d``'s devices (a forked process each), simulation time 0 = ``start`` s into the drive,
        ``lead`` s from now, until the drive's end."""
        from firmware_sim import live

        seconds = check_live(d, speed, start)
        devices = {name: _From(dev, start) for name, dev in d.rig().items()}
        targets = {name: pty.master for name, pty in self._ptys.items()}
        t0 = None
        schedule = [(t - start, msg) for t, msg in d.bus if start <= t < start + seconds]
        if self._hub is not None and schedule:
            from hil import replay

            t0 = time.monotonic() + CAN_LEAD
            track = replay.CanTrack(CAN, self._hub.bus_kwargs(1, CAN_BITRATE), schedule)
            self.bus = replay.start([track], speed=speed, t0=t0 + schedule[0][0] / speed)
        self.rig = live.start(devices, targets, speed, t0=t0, until=seconds, lead=lead)
        return self.rig

    def close(self) -> None:
        if self.bus is not None:
            self.bus.stop()
            try:
                self.bus.wait(5.0)
            except Exception:  # the replay's own failure is not the rig's to report at its close
                pass
        if self._hub is not None:
            self._hub.close()
        if self.rig is not None:
            self.rig.stop()
        for name, path in self.paths.items():
            if path.is_symlink() and os.readlink(path) == self.tty(name):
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
