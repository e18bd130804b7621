"""One bench run: a capture's raw channels, with the plan's faults, played onto a unit's ports while the
devices answer its commands; the unit's outputs recorded beside the stimulus as it was actually sent.

Ports: with ``ports_dir`` a pty per serial device at ``DIR/imu440``, ``DIR/superstar2``, ``DIR/kvh``
(symlinks to the pty slaves), ``DIR/can`` an slcan adapter end (``hil.canlink.SlcanHub``) where the capture
has ``/can/raw``, and ``DIR/out-can`` an slcan end the unit writes its CAN output to. Replay starts once
every input port (and ``out-can`` when a check reads it) is held open by a process other than the bench:
``/proc/*/fd`` is searched for the pty slave (the way ``hil.vserial.open_paths`` looks at one process).
Or device paths / pyserial URLs and python-can bus specs: then it starts at once.

Clocks: the record is on the monotonic clock; ``RESULT.mcap`` puts the run's start at ``t = 0`` with its
POSIX time as ``origin_ns``. A fault's ``start`` is seconds from the capture's start.
"""

from __future__ import annotations

import glob
import os
import random
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import can

from tools.bench.plan import CAN, Fault, Plan
from tools.errors import UserError

OPEN_SETTLE = 0.3  # s after the last port was opened: a unit's first reads come late while it starts
LEAD = 0.2  # s from go to the first item
OPEN_POLL = 0.05  # s between looks for who holds the ports
STATUS_EVERY = 1.0  # s
CAN_BITRATE = 500_000
END_SETTLE = 0.5  # s after the last item before the outputs are taken as complete
BEHIND_MAX = 60.0  # s after the schedule's end a port still sending its backlog may take before it is cut


@dataclass
class Options:
    capture: Path
    ports_dir: Path | None = None
    targets: Mapping[str, str] = field(default_factory=dict)  # device -> serial path or URL
    can_bus: str | None = None
    out_can: str | None = None
    speed: float = 1.0
    start: float | None = None  # s from the capture's start
    stop: float | None = None
    loop: int = 1
    open_timeout: float = 30.0
    devices: tuple[str, ...] | None = None  # the capture's devices to play (None: all it has)
    duration: float | None = None  # play at most this many s from the window's start (all of a shorter one)
    plan: Plan = field(default_factory=Plan)
    status: IO[str] | None = None  # the status line's stream (None: none)
    # called as live(stimulus, prepared, readers, t0) once the stimulus starts: a live view of what is
    # sent (navhil replay --live, tools.logger.live_feed.ReplayLive)
    live: Callable[[Any, Prepared, Mapping[str, Any], float], None] | None = None


@dataclass
class Prepared:
    schedules: dict[str, list[tuple[float, Any]]]  # as they will be played, faults applied
    bauds: dict[str, int]
    first: float  # capture time of the capture's start
    span: tuple[float, float]  # capture times of the played window
    faults: list[Fault]
    damage: list[dict[str, Any]] = field(default_factory=list)  # the capture's chunks that did not verify


@dataclass
class Outcome:
    prepared: Prepared
    t0: float | None  # monotonic s of the first item (None: never started)
    played: dict[str, Any]  # hil.stimulus.Played by port
    outputs: dict[str, list[tuple[float, can.Message]]]  # the unit's outputs, monotonic s
    ports: dict[str, str]  # name -> what the unit opens
    notes: list[str]  # why the run did not finish, one line each
    interrupted: bool = False
    unit_exit: int | None = None
    speed: float = 1.0
    origin: float = 0.0
    out_raw: dict[str, list[tuple[float, bytes]]] = field(default_factory=dict)  # serial outputs' reads
    serial_outputs: tuple[Any, ...] = ()  # the plan's SerialOutput each
    values: dict[str, str] = field(default_factory=dict)  # the placeholders filled in ({workdir}, ...)


def prepare(o: Options) -> Prepared:
    """The capture's schedules in the window, with the plan's faults applied (one line on a mistake)."""
    from tools.bench.plan import check_capture
    from tools.logger.bench import schedules

    damage: list[dict[str, Any]] = []
    plans, bauds = schedules(o.capture, damage=damage)
    first = min(s[0][0] for s in plans.values())
    last = max(s[-1][0] for s in plans.values())
    length = last - first
    if o.devices is not None:
        lacking = [d for d in o.devices if d not in plans]
        if lacking:
            raise UserError(f"{o.capture} has no {', '.join(lacking)} to play (it has "
                            f"{', '.join(sorted(plans))})")
        for i, f in enumerate(o.plan.faults):
            if f.device not in o.devices:
                raise UserError(f"faults[{i}] ({f.kind}) is on {f.device}, which is not among the devices "
                                f"played ({', '.join(o.devices)})")
        plans = {d: s for d, s in plans.items() if d in o.devices}
    check_capture(o.plan, set(plans), (0.0, length))
    a = 0.0 if o.start is None else o.start
    b = length + 1.0 if o.stop is None else o.stop
    if a >= length:
        raise UserError(f"--from {a:g} s is after the capture's end ({length:.1f} s)")
    if o.stop is not None and o.stop > length + 1.0:
        raise UserError(f"--to {o.stop:g} s is after the capture's end ({length:.1f} s)")
    if b <= a:
        raise UserError("--to must be after --from")
    if o.duration is not None:
        b = min(b, a + o.duration)
    window = {d: [(t, x) for t, x in s if first + a <= t < first + b] for d, s in plans.items()}
    for f in o.plan.faults:
        if not (a <= f.start < b):
            raise UserError(f"the {f.kind} fault at {f.start:g} s is outside the window played "
                            f"({a:g} to {min(b, length):.1f} s)")
        window[f.device] = apply(f, window[f.device], first, bauds)
    window = {d: s for d, s in window.items() if s}
    if not window:
        raise UserError(f"{o.capture}: nothing to play between {a:g} and {b:g} s")
    return Prepared(window, bauds, first, (first + a, first + min(b, length)), list(o.plan.faults), damage)


def check_load(prepared: Prepared, speed: float) -> None:
    """One line when a serial device's schedule needs more of its line than its baud carries at
    ``speed`` (10 bits a byte): it would fall behind the capture's timing."""
    from hil import replay

    for d, s in prepared.schedules.items():
        if d == CAN or len(s) < 2:
            continue
        load = replay.line_load(replay.SerialTrack(d, -1, s, prepared.bauds[d]), speed)
        if load > 1:
            raise UserError(f"at --speed {speed:g} {d} needs {load:.0%} of its {prepared.bauds[d]} baud line")


def apply(f: Fault, schedule: list[tuple[float, Any]], first: float, bauds: Mapping[str, int]
          ) -> list[tuple[float, Any]]:
    """One fault onto its device's schedule (``hil.faults``), its span at ``first + start``."""
    from hil import faults

    a, b = first + f.start, first + f.end
    rng = random.Random(f.seed)
    p = f.params
    kinds: dict[str, Callable[[], list]] = {
        "gps-outage": lambda: faults.gps_outage(schedule, a, b),
        "silence": lambda: faults.silence(schedule, a, b),
        "corrupt": lambda: faults.corrupt(schedule, a, b, float(p.get("rate", 1e-3)), rng),
        "garbage": lambda: faults.garbage(schedule, a, b, rng, float(p.get("every", 0.5)),
                                          int(p.get("length", 32))),
        "truncate": lambda: faults.truncate(schedule, a, b, rng, float(p.get("rate", 1.0))),
        "delay": lambda: faults.delay(schedule, a, b, rng, float(p.get("latency", 0.0)),
                                      float(p.get("jitter", 0.0))),
        "clock": lambda: faults.clock(schedule, a, b, float(p.get("ppm", 0.0)), float(p.get("step", 0.0))),
        "baud": lambda: faults.baud(schedule, a, b, int(p["baud"]), bauds[f.device]),
        "can-drop": lambda: faults.can_drop(schedule, a, b, float(p.get("rate", 0.1)), rng),
        "can-error": lambda: faults.can_error(schedule, a, b, rng, float(p.get("rate", 10.0))),
        "bus-off": lambda: faults.bus_off(schedule, a, b),
        "babble": lambda: faults.babble(schedule, a, b, rng, float(p.get("load", 0.5)),
                                        bauds.get(CAN, CAN_BITRATE), int(p.get("id", 0))),
    }
    return kinds[f.kind]()


def responder(device: str, baud: int) -> Any:
    """The device's firmware model, to answer the unit's commands (ping, rate, baud, read back). It
    never streams: the capture does; polled samples read zeros."""
    import numpy as np

    from firmware_sim.compass_model import CompassReadings
    from firmware_sim.devices.imu440 import CODE_OF_BAUD, Imu440
    from firmware_sim.devices.kvh import Kvh
    from firmware_sim.devices.superstar2 import Superstar2
    from firmware_sim.errors import ImuSamples
    from firmware_sim.gps_model import GpsFixes

    z = np.zeros(2)
    if device == "imu440":
        samples = ImuSamples(np.array([0.0, 0.01]), np.zeros((2, 3)), np.zeros((2, 3)), z, np.zeros((2, 3)),
                             np.zeros(2, bool))
        from drivers.imu440.messages import FIELD_BAUD

        return Imu440(samples, {FIELD_BAUD: CODE_OF_BAUD[baud]} if baud in CODE_OF_BAUD else None)
    if device == "superstar2":
        fixes = GpsFixes(z, z, z, z, np.zeros((2, 3)), np.zeros(2, bool), np.zeros(2, np.int32), z, z, z,
                         np.zeros(2, np.int32), np.zeros((2, 3)))
        return Superstar2(fixes, 0.0, baud=baud)
    if device == "kvh":
        return Kvh(CompassReadings(z, z, np.ones(2, bool), z), baud=baud)
    return None


def holders(path: str, exclude: set[int]) -> set[int]:
    """The processes (but ``exclude``) holding ``path`` open, from ``/proc/*/fd``."""
    out = set()
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit() or int(entry.name) in exclude:
            continue
        try:
            fds = os.scandir(f"/proc/{entry.name}/fd")
            for fd in fds:
                try:
                    if os.readlink(fd.path) == path:
                        out.add(int(entry.name))
                        break
                except OSError:
                    continue
        except OSError:
            continue
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[-1][:1] not in ("Z", "X")
    except OSError:
        return False


class _Reader(threading.Thread):
    """A CAN output of the unit, read into a list of (monotonic s, message)."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(daemon=True, name="navhil-bench-out")
        self.bus = bus
        self.got: list[tuple[float, can.Message]] = []
        self.halt = threading.Event()
        self.error = ""

    def run(self) -> None:
        while not self.halt.is_set():
            try:
                m = self.bus.recv(0.05)
            except (can.CanError, OSError, ValueError) as e:
                self.error = str(e) or type(e).__name__
                return
            if m is not None:
                self.got.append((time.monotonic(), m))

    def close(self) -> None:
        self.halt.set()
        self.join(2.0)
        self.bus.shutdown()


def run(o: Options, prepared: Prepared, workdir: Path, announce: Callable[[dict[str, str]], None]) -> Outcome:
    """Play ``prepared`` onto the ports, with the unit of the plan if it has one; ``announce`` gets the
    port names once they exist. Ctrl-C (KeyboardInterrupt) ends the run with its record."""
    import multiprocessing as mp

    from hil import stimulus
    from hil.canlink import SlcanHub
    from hil.vserial import PtyPair
    from tools.bench.outputs import OutCan, SerialOut

    ptys: dict[str, PtyPair] = {}
    hubs: list[SlcanHub] = []
    links: list[Path] = []
    notes: list[str] = []
    ports: dict[str, str] = {}  # name -> what the unit opens
    watch: dict[str, str] = {}  # name -> the pty slave to see opened
    channel_open: dict[str, Callable[[], bool]] = {}  # name -> whether the unit opened its slcan channel
    unit_proc: subprocess.Popen | None = None
    readers: dict[str, _Reader | OutCan | SerialOut] = {}
    sim = None
    t0 = None
    interrupted = False
    played: dict[str, Any] = {}
    plan = o.plan
    serial_devices = [d for d in prepared.schedules if d != CAN]
    if o.ports_dir is None:
        missing = [d for d in serial_devices if d not in o.targets]
        if missing:
            raise UserError(f"no port for {', '.join(missing)}: give --ports-dir or its option")
        if CAN in prepared.schedules and o.can_bus is None:
            raise UserError("the capture has /can/raw: give --ports-dir or --can BUS")
    reads_out = any(c.output == "out-can" for c in plan.checks)
    serial_outs: dict[str, SerialOut] = {}
    values = {"python": sys.executable, "ports": str(o.ports_dir or ""), "workdir": str(workdir)}
    if plan.unit is not None:  # filled in before any port is made: a device it names may not be played
        from tools.bench.plan import unit_command

        command = unit_command(plan.unit.command, values, {d: prepared.bauds[d] for d in prepared.schedules})
    try:
        tracks: list[Any] = []
        if o.ports_dir is not None:
            from firmware_sim.rig import LiveError, _link

            try:
                o.ports_dir.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise UserError(f"cannot make --ports-dir {o.ports_dir}: {e.strerror}") from None
            for d in serial_devices:
                ptys[d] = PtyPair()
            if CAN in prepared.schedules:
                hubs.append(SlcanHub(2))
            out_end = OutCan()
            serial_outs = {s.output: SerialOut(s.baud) for s in plan.outputs}
            for d, p in ptys.items():
                watch[d] = p.path
            if CAN in prepared.schedules:
                watch[CAN] = hubs[0].paths[0]
                channel_open[CAN] = lambda: hubs[0].is_open(0)
            if reads_out:
                watch["out-can"] = out_end.path
                channel_open["out-can"] = out_end.is_open
            for c in plan.checks:
                if c.output in serial_outs:
                    watch[c.output] = serial_outs[c.output].path
            slaves = {**{d: p.path for d, p in ptys.items()}, "out-can": out_end.path,
                      **{n: r.path for n, r in serial_outs.items()}}
            if CAN in prepared.schedules:
                slaves[CAN] = hubs[0].paths[0]
            for name in slaves:
                where = o.ports_dir / name
                if where.exists() and not where.is_symlink():
                    raise UserError(f"{where} exists and is not a symlink: give another --ports-dir")
            for d in ptys:
                ports[d] = str(o.ports_dir / d)
            if CAN in prepared.schedules:
                ports[CAN] = str(o.ports_dir / CAN)
            ports["out-can"] = str(o.ports_dir / "out-can")
            ports.update({n: str(o.ports_dir / n) for n in serial_outs})
        else:
            for s in plan.outputs:
                assert s.port is not None
                try:
                    serial_outs[s.output] = SerialOut(s.baud, s.port)
                except (OSError, ValueError) as e:
                    raise UserError(f"cannot open {s.output}'s port {s.port}: {e}") from None
                ports[s.output] = s.port
        for d in serial_devices:
            target: int | str = ptys[d].master if d in ptys else o.targets[d]
            tracks.append(stimulus.SerialPort(d, target, prepared.schedules[d], prepared.bauds[d],
                                              responder(d, prepared.bauds[d])))
        if CAN in prepared.schedules:
            bitrate = prepared.bauds.get(CAN, CAN_BITRATE)
            if o.ports_dir is not None:
                tracks.append(stimulus.CanPort(CAN, hubs[0].bus_kwargs(1, bitrate), prepared.schedules[CAN],
                                               error_frames=False))
            else:
                assert o.can_bus is not None
                tracks.append(stimulus.CanPort(CAN, o.can_bus, prepared.schedules[CAN],
                                               error_frames=not o.can_bus.startswith("slcan")))
                ports[CAN] = o.can_bus
        for d in serial_devices:
            if d in o.targets:
                ports[d] = o.targets[d]
        try:
            sim = stimulus.Stimulus(tracks, o.speed, o.loop)
        except stimulus.StimulusError as e:
            raise UserError(f"cannot open the ports: {str(e).splitlines()[0]}") from None
        mine = {os.getpid(), *(p.pid for p in mp.active_children() if p.pid)}
        out_spec = o.out_can
        if o.ports_dir is not None:
            readers["out-can"] = out_end
        elif out_spec is not None:
            from drivers import ports as dports

            readers["out-can"] = _Reader(dports.open_can(out_spec))
            ports["out-can"] = out_spec
        readers.update(serial_outs)
        for r in readers.values():
            r.start()
        if o.ports_dir is not None:  # the names appear only once the bench is ready to see them opened
            try:
                for name, slave in slaves.items():
                    links.append(_link(o.ports_dir / name, slave))
            except LiveError as e:
                raise UserError(str(e)) from None
        announce(ports)
        if plan.unit is not None:
            unit_proc = _start_unit(command, workdir)
        # wait for the unit to hold every port
        deadline = time.monotonic() + o.open_timeout
        held: dict[str, set[int]] = {}
        while len(held) < len(watch):
            for name, path in watch.items():
                if name not in held:
                    pids = holders(path, mine)
                    if pids and channel_open.get(name, lambda: True)():
                        held[name] = pids
            if len(held) == len(watch):
                break
            if unit_proc is not None and unit_proc.poll() is not None:
                notes.append(f"the unit ended (exit {unit_proc.returncode}) before it opened "
                             f"{', '.join(n for n in watch if n not in held)}")
                break
            if time.monotonic() > deadline:
                names = [ports[n] for n in watch if n not in held]
                notes.append(f"nobody opened {', '.join(names)} within --open-timeout {o.open_timeout:g} s")
                break
            time.sleep(OPEN_POLL)
        if not notes and plan.unit is not None and plan.unit.ready is not None:
            ready = plan.unit.ready.format(**values)
            while not glob.glob(glob.escape(os.path.dirname(ready)) + "/" + os.path.basename(ready)):
                if unit_proc is not None and unit_proc.poll() is not None:
                    notes.append(f"the unit ended (exit {unit_proc.returncode}) before it was ready")
                    break
                if time.monotonic() > deadline:
                    notes.append(f"the unit was not ready ({ready} did not appear) within --open-timeout "
                                 f"{o.open_timeout:g} s")
                    break
                time.sleep(OPEN_POLL)
        if not notes:
            time.sleep(OPEN_SETTLE if watch else 0.0)
            t0 = time.monotonic() + LEAD
            sim.go(t0)
            if o.live is not None:
                o.live(sim, prepared, readers, t0)
            _follow(sim, prepared, held, unit_proc, readers, notes, o.status, t0)
    except KeyboardInterrupt:
        interrupted = True
        notes.append("interrupted")
    finally:
        try:
            if sim is not None:
                sim.stop()
                try:
                    played = sim.result(15.0)
                except (stimulus.StimulusError, TimeoutError) as e:
                    notes.append(f"the bench's port process failed: {str(e).splitlines()[0]}")
                finally:
                    sim.kill()
            unit_exit = _stop_unit(unit_proc, plan, notes, workdir)
            time.sleep(0.1 if readers else 0.0)
            for r in readers.values():
                r.close()
                if r.error:
                    notes.append(f"reading the unit's output failed: {r.error}")
        finally:
            for link in links:
                if link.is_symlink():
                    link.unlink()
            for hub in hubs:
                hub.close()
            for p in ptys.values():
                p.close()
    origin = min(s[0][0] for s in prepared.schedules.values())
    outputs: dict[str, list[tuple[float, Any]]] = {n: r.got for n, r in readers.items()
                                                   if n not in serial_outs}
    for s in plan.outputs:
        if s.output in serial_outs:
            outputs[s.output] = decode_output(s, serial_outs[s.output].got)
    return Outcome(prepared, t0, played, outputs, ports, notes, interrupted, unit_exit, o.speed, origin,
                   {n: r.got for n, r in serial_outs.items()}, plan.outputs, values)


def decode_output(s: Any, reads: list[tuple[float, bytes]]) -> list[tuple[float, Any]]:
    """A serial output's frames, ``(first byte's time, frame)``, by its device's decoder (none without)."""
    from drivers import registry

    if s.device is None:
        return []
    dec = registry.get(s.device).decoder(s.baud)
    frames = [f for t, data in reads for f in dec.feed(data, t)]
    frames.extend(dec.finish())
    return [(f.t, f) for f in frames if f.t is not None]


def _follow(sim: Any, prepared: Prepared, held: Mapping[str, set[int]], unit_proc: subprocess.Popen | None,
            readers: Mapping[str, Any], notes: list[str], status: IO[str] | None, t0: float) -> None:
    """Until the last item is off (a line paced behind its schedule, e.g. garbage on a busy 4800 baud
    line, sends after the schedule's end) and the unit has had time to answer: status line every second,
    the run ended early when the unit dies."""
    end = (sim.end or t0) + END_SETTLE
    next_status = time.monotonic() + STATUS_EVERY
    total = sum(len(p.schedule) for p in sim.ports) * sim.loops
    sendable = sum(1 for p in sim.ports for _, x in p.schedule if not isinstance(x, bytes) or x) * sim.loops
    all_sent: float | None = None
    while True:
        now = time.monotonic()
        if all_sent is None and sum(int(sim.progress[2 * k]) for k in range(len(sim.ports))) >= sendable:
            all_sent = now
        if now >= end and all_sent is not None and now >= all_sent + END_SETTLE:
            break
        if now >= end + BEHIND_MAX:
            notes.append(f"the ports were still sending {BEHIND_MAX:g} s after the schedule's end: cut")
            return
        if unit_proc is not None and unit_proc.poll() is not None:
            notes.append(f"the unit ended (exit {unit_proc.returncode}) {time.monotonic() - t0:.1f} s into "
                         "the run")
            return
        for name, pids in held.items():
            if not any(_alive(p) for p in pids):
                notes.append(f"the unit holding {name} (pid {', '.join(map(str, sorted(pids)))}) ended "
                             f"{time.monotonic() - t0:.1f} s into the run")
                return
        if not sim.running and sim.end is not None and (time.monotonic() < sim.end - 0.5 or all_sent is None):
            notes.append("the bench's port process ended early")
            return
        now = time.monotonic()
        if status is not None and now >= next_status:
            next_status += STATUS_EVERY
            print(status_line(sim, readers, now - t0, end - END_SETTLE - t0, total), file=status, flush=True)
        time.sleep(0.05)
    if status is not None:  # the run's totals
        print(status_line(sim, readers, time.monotonic() - t0, end - END_SETTLE - t0, total), file=status,
              flush=True)


def status_line(sim: Any, readers: Mapping[str, Any], elapsed: float, length: float, total: int) -> str:
    """``replay: 12 s of 60 s, 20%: imu440 1200 sent, late p99 0.31 ms (last 1 s <= 0.52 ms); ...;
    out-can 2400 received``: per port the items sent, their lateness p99 over the run so far (from the
    stimulus's histogram: to the top of its bin, 12 % wide) and the worst since the last line."""
    parts = []
    sent_all = 0
    for k, p in enumerate(sim.ports):
        sent = int(sim.progress[2 * k])
        sent_all += sent
        p99 = sim.lateness_quantile(k, 0.99)
        figure = "-" if p99 is None else f"{p99 * 1e3:.2f} ms"
        worst = sim.worst_lateness(k) * 1e3
        parts.append(f"{p.name} {sent} sent, late p99 {figure} (last 1 s <= {worst:.2f} ms)")
    parts += [f"{n} {len(r.got)} received" for n, r in readers.items()]
    done = sent_all / total if total else 1.0
    return f"replay: {max(0.0, elapsed):.0f} s of {max(0.0, length):.0f} s, {done:.0%}: " + "; ".join(parts)


def _start_unit(command: list[str], workdir: Path) -> subprocess.Popen:
    from hil.vserial import parent_death_signal

    err = open(workdir / "unit-stderr.txt", "w")
    try:
        return subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=err, stderr=err,
                                preexec_fn=parent_death_signal())
    except OSError as e:
        raise UserError(f"cannot start the unit {command[0]}: {e.strerror}") from None
    finally:
        err.close()


def _stop_unit(proc: subprocess.Popen | None, plan: Plan, notes: list[str], workdir: Path) -> int | None:
    import signal

    if proc is None:
        return None
    assert plan.unit is not None
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(plan.unit.stop_timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            notes.append(f"the unit did not end within {plan.unit.stop_timeout:g} s of SIGINT: killed")
    rc = proc.returncode
    if rc not in (0, None):
        text = (workdir / "unit-stderr.txt").read_text(errors="replace").strip().splitlines()
        notes.append(f"the unit exited {rc}: {text[-1] if text else 'no output'}")
    return rc


def sent_frames(outcome: Outcome) -> dict[str, list[Any]]:
    """Per serial device the frames of what was actually sent (stream and answers, decoded at the
    device's baud), each stamped with its first byte's actual time (monotonic s)."""
    from drivers import registry

    out: dict[str, list[Any]] = {}
    for name, chunks in played_reads(outcome).items():
        if name == CAN:
            continue
        dec = registry.get(name).decoder(outcome.prepared.bauds[name])
        frames = []
        for t, data in chunks:
            frames.extend(dec.feed(data, t))
        frames.extend(dec.finish())
        out[name] = frames
    return out


def played_reads(outcome: Outcome) -> dict[str, list[tuple[float, Any]]]:
    """What each port actually sent, ``(monotonic s, bytes or can.Message)`` in time order: the schedule's
    items at their actual times, and the devices' answers."""
    out: dict[str, list[tuple[float, Any]]] = {}
    for name, p in outcome.played.items():
        items = outcome.prepared.schedules[name]
        sent = [(float(t), items[int(i)][1]) for t, i in zip(p.actual, p.index, strict=True)]
        if name != CAN:
            sent = sorted([*sent, *p.replies], key=lambda e: e[0])
        out[name] = sent
    return out


def write_result(outcome: Outcome, path: Path, report: Mapping[str, Any] | None) -> Path:
    """RESULT.mcap: the stimulus as sent with the devices' answers (``/{device}/raw`` and the channels
    decoded from it, ``/can/raw``), the unit's commands to each device (``/{device}-host/messages``), its
    outputs (``/out-can/messages``: parameter group, candump text), the faults (``/faults/messages``) and
    the report (metadata ``bench``). ``t = 0`` is the first thing recorded (a unit's set-up commands
    come before the replay starts); a navhil capture, so ``navhil info`` and Foxglove read it."""
    import dataclasses
    import json

    from drivers.frames import MessageFrame, frame_to_dict
    from tools.bench.checks import message_name
    from tools.capture.codecs import can_text
    from tools.capture.writer import CaptureWriter

    t0 = outcome.t0 if outcome.t0 is not None else time.monotonic()
    p = outcome.prepared
    devices: dict[str, Any] = {d: {"baud": b} for d, b in p.bauds.items() if d != CAN}
    if CAN in p.bauds:
        devices[CAN] = {"bus": f"slcan:bench@{p.bauds[CAN]}"}
    for s in outcome.serial_outputs:
        devices[s.output] = {"baud": s.baud, "output": True, "decoded_as": s.device}
    bench = {"ports": outcome.ports, "faults": [f.as_dict() for f in p.faults]}
    meta = {"devices": devices, "source": "navhil replay", "bench": bench}
    entries: list[tuple[float, int, Callable[[CaptureWriter, float], None]]] = []  # monotonic s

    def add(t: float, fn: Callable[[CaptureWriter, float], None]) -> None:
        entries.append((t, len(entries), fn))

    for name, reads in played_reads(outcome).items():
        for t, x in reads:
            if name == CAN:
                add(t, lambda w, rel, x=x: w.can(rel, x))
            else:
                add(t, lambda w, rel, x=x, name=name: w.raw(name, rel, x))
    for frames in sent_frames(outcome).values():
        for f in frames:
            if f.t is not None:
                add(f.t, lambda w, rel, f=f: w.frame(dataclasses.replace(f, t=rel)))
    for name, pl in outcome.played.items():
        for t, data in pl.host:
            f = MessageFrame(f"{name}-host", "command", None, {"hex": data.hex()})
            add(t, lambda w, rel, f=f: w.frame(dataclasses.replace(f, t=rel)))
    for name, got in outcome.outputs.items():
        for t, m in got:
            if isinstance(m, can.Message):
                f = MessageFrame(name, message_name(m) or "can", None, {
                    "candump": can_text(m).decode(), "id": m.arbitration_id, "hex": bytes(m.data).hex()})
            else:  # a serial output's frame, decoded
                f = MessageFrame(name, type(m).__name__, None, frame_to_dict(dataclasses.replace(m, t=None)))
            add(t, lambda w, rel, f=f: w.frame(dataclasses.replace(f, t=rel)))
    for name, reads in outcome.out_raw.items():
        for t, data in reads:
            add(t, lambda w, rel, data=data, name=name: w.raw(name, rel, data))
    for f in p.faults:
        a, b = fault_span(outcome, f)
        frame = MessageFrame("faults", f.kind, None, {**f.as_dict(), "run_start": a - t0, "run_end": b - t0})
        add(a, lambda w, rel, frame=frame: w.frame(dataclasses.replace(frame, t=rel)))
    zero = min([t0, *(e[0] for e in entries)])
    origin_ns = time.time_ns() - round((time.monotonic() - zero) * 1e9)
    entries.sort(key=lambda e: (e[0], e[1]))
    with CaptureWriter(path, meta, origin_ns) as w:
        for t, _, fn in entries:
            fn(w, t - zero)
        if report is not None:
            w.add_metadata("bench", {"report": json.dumps(report)})
    return path


def fault_span(outcome: Outcome, f: Fault) -> tuple[float, float]:
    """A fault's span on the monotonic clock of the run."""
    t0 = outcome.t0 if outcome.t0 is not None else 0.0
    a = t0 + (outcome.prepared.first + f.start - outcome.origin) / outcome.speed
    return a, a + f.duration / outcome.speed
