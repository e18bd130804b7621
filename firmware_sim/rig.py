"""The simulated rig on pty ports: a pty per device, reached through a stable symlink ``DIR/<device>``
(``DIR/imu440``, ``DIR/superstar2``, ``DIR/kvh``), made at once so that a logger can open them before the
devices run; the devices themselves run in processes of their own (``firmware_sim.live``) from any point
of their drive. With ``can`` the vehicle's CAN bus too: an slcan adapter end at ``DIR/can``
(``hil.canlink.SlcanHub``; the logger opens it with ``--can slcan:DIR/can@250000``) carrying the drive's
wheel speed (``hil.replay``, on the devices' clock). A mistake in what was asked (a folder that is a
file, a start outside the drive, a speed the lines cannot carry) is a ``LiveError``.

``run(..., on_sent=F)`` also tells ``F(device, t, data)`` what each device sends (its stream and its
answers) and, with the bus, each CAN frame, at monotonic ``t`` when it goes out: a live view of the
rig (``navhil simulate --live --view``). Each device's process writes what it sends into a pipe of its
own, never waiting (a record the pipe has no room for is lost to the view, not to the line); a thread
of this process reads the pipes and calls ``F`` when each item is due.
"""

from __future__ import annotations

import heapq
import os
import select
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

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
SENT_HEADER = struct.Struct("<dI")  # one record of what a device sent: simulation time (s), length
SENT_PIECE = select.PIPE_BUF - SENT_HEADER.size  # bytes per record: a record up to PIPE_BUF is written whole
RELAY_POLL = 0.1  # s: the relay's longest wait between looks at its stop flag
OnSent = Callable[[str, float, Any], None]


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
        self._relay: _Relay | None = None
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

    def run(self, d: Drive, speed: float = 1.0, start: float = 0.0, lead: float = 0.1,
            on_sent: OnSent | None = None) -> LiveRig:
        """Start ``d``'s devices (a forked process each), simulation time 0 = ``start`` s into the drive,
        ``lead`` s from now, until the drive's end; ``on_sent`` is told what they send (module
        docstring)."""
        from firmware_sim import live

        seconds = check_live(d, speed, start)
        sims = d.rig()
        pipes = {name: os.pipe() for name in sims} if on_sent is not None else {}
        for _, w in pipes.values():
            os.set_blocking(w, False)
        devices = {name: _From(dev, start, pipes[name][1] if pipes else None) for name, dev in sims.items()}
        targets = {name: pty.master for name, pty in self._ptys.items()}
        t0 = None
        schedule = [(t - start, msg) for t, msg in d.bus if start <= t < start + seconds]
        if self._hub is not None and schedule:
            from hil import replay

            t0 = time.monotonic() + CAN_LEAD
            track = replay.CanTrack(CAN, self._hub.bus_kwargs(1, CAN_BITRATE), schedule)
            self.bus = replay.start([track], speed=speed, t0=t0 + schedule[0][0] / speed)
        self.rig = live.start(devices, targets, speed, t0=t0, until=seconds, lead=lead)
        if on_sent is not None:
            bus = schedule if self._hub is not None else []
            self._relay = _Relay(pipes, bus, self.rig.t0, speed, on_sent)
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
        if self._relay is not None:  # after the devices: none writes into a pipe whose reader has gone
            self._relay.close()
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
    device's t + offset (``firmware_sim.live.serve`` runs every device from its time 0). With
    ``sent`` (the write end of a non-blocking pipe) it also writes there what it sends."""

    def __init__(self, device: SimDevice, offset: float, sent: int | None = None) -> None:
        self.device, self.offset, self.sent = device, offset, sent

    @property
    def baud(self) -> int:
        return self.device.baud

    def output(self, t0: float, t1: float) -> Schedule:
        out = [(t - self.offset, data) for t, data in self.device.output(t0 + self.offset, t1 + self.offset)]
        if self.sent is not None:
            for t, data in out:
                self._tell(t, data)
        return out

    def handle(self, data: bytes, t: float) -> bytes:
        reply = self.device.handle(data, t + self.offset)
        if self.sent is not None and reply:
            self._tell(t, reply)
        return reply

    def _tell(self, t: float, data: bytes) -> None:
        assert self.sent is not None
        for j in range(0, len(data), SENT_PIECE):
            piece = data[j:j + SENT_PIECE]
            try:
                os.write(self.sent, SENT_HEADER.pack(t, len(piece)) + piece)
            except OSError:  # full (nobody reads fast enough) or gone: the view loses it, the line does not
                pass

    def line_busy(self, t: float, data: bytes) -> None:
        self.device.line_busy(t + self.offset, data)


class _Relay:
    """The thread that reads what the devices' processes say they sent (``pipes``: device -> (read fd,
    write fd)) and, with ``bus`` (simulation s, CAN message), the bus's frames, and calls ``on_sent``
    with each at its monotonic time (``t0`` + simulation time / ``speed``) once it is due."""

    def __init__(self, pipes: dict[str, tuple[int, int]], bus: list[tuple[float, Any]], t0: float,
                 speed: float, on_sent: OnSent) -> None:
        self._pipes = pipes
        self._names = {r: name for name, (r, _) in pipes.items()}
        self._bufs = {r: b"" for r in self._names}
        self._t0, self._speed, self._on_sent = t0, speed, on_sent
        self._due: list[tuple[float, int, str, Any]] = []
        self._n = 0
        for t, msg in bus:
            self._push(t, CAN, msg)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="navhil-sim-relay", daemon=True)
        self._thread.start()

    def _push(self, t: float, name: str, item: Any) -> None:
        heapq.heappush(self._due, (self._t0 + t / self._speed, self._n, name, item))
        self._n += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            while self._due and self._due[0][0] <= now:
                due, _, name, item = heapq.heappop(self._due)
                try:
                    self._on_sent(name, due, item)
                except Exception:  # the view's failure must not end the relay of the others
                    pass
            wait = RELAY_POLL if not self._due else min(RELAY_POLL, max(0.0, self._due[0][0] - now))
            ready = select.select(list(self._names), [], [], wait)[0] if self._names else time.sleep(wait)
            for r in ready or ():
                self._take(r)

    def _take(self, r: int) -> None:
        try:
            chunk = os.read(r, 1 << 16)
        except OSError:
            chunk = b""
        if not chunk:  # no writer left: nothing more will come from it
            del self._names[r]
            return
        buf = self._bufs[r] + chunk
        while len(buf) >= SENT_HEADER.size:
            t, n = SENT_HEADER.unpack_from(buf)
            if len(buf) < SENT_HEADER.size + n:
                break
            self._push(t, self._names[r], buf[SENT_HEADER.size:SENT_HEADER.size + n])
            buf = buf[SENT_HEADER.size + n:]
        self._bufs[r] = buf

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for r, w in self._pipes.values():
            for fd in (r, w):
                try:
                    os.close(fd)
                except OSError:
                    pass
