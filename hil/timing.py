"""How well a replay arrived: record what a receiver read, in a process of its own, and compare it with
the schedule that was sent.

``record`` reads serial ports with ``drivers.ports.TimedReader`` (the logger's reader: each read stamped
with the arrival time of its first byte) and CAN buses with ``bus.recv`` stamped on return, on the
monotonic clock: a thread per port in one receiving process, or a process per port (``per_port``; at
real-time priority threads of one process still wait for each other's GIL, see
benchmarks/replay_timing.py).

``rig_schedule`` is the rig's nominal traffic as real device packets, the load the tests, the benchmark
and a HIL self-test send when there is no capture to replay.

``compare`` decodes both sides with the drivers registry decoders and aligns the frames by content and
order (``t`` excluded, frames compared exactly): a sent frame with no received frame at its place is lost,
a received frame at the place of a different sent one is altered, a received copy of a frame already
matched is duplicated. The arrival-time error is the received frame's ``t`` minus the sent frame's
(first byte's scheduled time), over the matched frames, in microseconds.
"""

from __future__ import annotations

import bisect
import calendar
import dataclasses
import math
import multiprocessing.connection as mpc
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from drivers import ports, registry
from drivers.frames import Frame, GpsFrame, HeadingFrame, ImuFrame
from hil.replay import BusSpec, Workers, open_bus, work_in_child

CAN_POLL = 0.05  # s: longest wait in bus.recv between looks at the clock and the stop flag
REALIGN = 64  # frames: how far compare looks for where two differing records line up again
NEVER = 1 << 62


Schedule = list[tuple[float, bytes]]  # (t s, bytes) in time order
RIG_RATES = {"imu440": 100.0, "superstar2": 1.0, "kvh": 10.0}  # Hz: S1, message #20, HDM
RIG_BAUDS = {name: registry.get(name).baud for name in RIG_RATES}


def rig_schedule(seconds: float, rates: Mapping[str, float] = RIG_RATES) -> dict[str, Schedule]:
    """The rig's traffic as schedules of real device packets, ``(t s, bytes)`` from t = 0: IMU-440 S1,
    Superstar II #20 and KVH HDM (``rates`` Hz), values changing from packet to packet so that a lost,
    repeated or damaged packet shows. The devices start a few ms apart, as free-running devices do."""
    makers = {"imu440": _imu_packet, "superstar2": _gps_packet, "kvh": _heading_packet}
    offsets = {"imu440": 0.0, "superstar2": 0.0047, "kvh": 0.0031}
    return {name: [(offsets[name] + k / rate, makers[name](k)) for k in range(int(seconds * rate))]
            for name, rate in rates.items()}


def _imu_packet(k: int) -> bytes:
    w = 2 * math.pi * k / 100
    frame = ImuFrame("imu440", "S1", None, (0.5 * math.sin(w), 0.25 * math.cos(w), -9.80665),
                     (0.01 * math.cos(w), -0.02, 0.1 * math.sin(w)), 25.0, (25.0, 25.5, 26.0), None, 0,
                     k & 0xFFFF)
    return registry.get("imu440").encode(frame)


def _gps_packet(k: int) -> bytes:
    frame = GpsFrame("superstar2", "ss2-20", None, lat=math.radians(45.0 + 1e-5 * k), lon=math.radians(-75.5),
                     height=80.0 + 0.1 * k, vel_enu=(10.0, 0.5, 0.0), speed=10.0125, track=math.radians(87.1),
                     hfom=3.0, vfom=5.0, hdop=1.2, vdop=2.0, sats=9, mode="3d",
                     utc=calendar.timegm((2025, 7, 1, 8, 30, 0)) + k)
    return registry.get("superstar2").encode(frame)


def _heading_packet(k: int) -> bytes:
    frame = HeadingFrame("kvh", "HDM", None, math.radians((87.0 + 0.7 * k) % 360.0))
    return registry.get("kvh").encode(frame)


class RecordError(Exception):
    """A receiver that could not open its ports or failed while reading."""


@dataclass(frozen=True)
class SerialSource:
    """A serial port to record: a pyserial URL or device path (a pty's ``path``) at ``baud``."""

    url: str
    baud: int


@dataclass(frozen=True)
class CanSource:
    """A CAN bus to record (``drivers.ports.open_can`` spec or ``can.Bus`` keyword arguments)."""

    bus: BusSpec


Source = SerialSource | CanSource


class Recorder:
    """A receiving process: ``stop()`` ends it early, ``wait()`` returns what each port delivered as
    ``(monotonic s, bytes)`` per read, or ``(monotonic s, can.Message)`` per CAN frame."""

    def __init__(self, workers: Workers) -> None:
        self._workers = workers
        self._result: dict[str, list[tuple[float, Any]]] | None = None

    def stop(self) -> None:
        self._workers.stop_event.set()

    def wait(self, timeout: float | None = None) -> dict[str, list[tuple[float, Any]]]:
        if self._result is None:
            parts = self._workers.results(timeout)
            self._result = {name: got for part in parts for name, got in part.items()}
        return self._result

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        self._workers.close(self.wait, interrupted=exc_type is not None)


def record(sources: Mapping[str, Source], until: float, counts: Mapping[str, int] | None = None,
           realtime: int | None = None, per_port: bool = False) -> Recorder:
    """Start recording ``sources`` in another process until monotonic time ``until`` (s), or for a port
    until it has delivered ``counts[name]`` CAN frames or bytes; returns once every port is open.
    ``realtime``: SCHED_FIFO priority of the receiving process (as ``hil.replay.start``); ``per_port``:
    a process per port in place of a thread per port."""
    groups = [{name: src} for name, src in sources.items()] if per_port else [dict(sources)]
    args = [(g, until, dict(counts or {})) for g in groups]
    return Recorder(Workers(_child, args, "navhil-record", RecordError, realtime))


def _child(sources: dict[str, Source], until: float, counts: dict[str, int], stop: Any,
           conn: mpc.Connection) -> None:
    def work(readers: dict[str, Any]) -> dict[str, list[tuple[float, Any]]]:
        got: dict[str, list[tuple[float, Any]]] = {name: [] for name in sources}
        errors: list[str] = []

        def run(name: str) -> None:
            try:
                readers[name](got[name], until, counts.get(name), stop)
            except Exception as e:
                errors.append(f"{name}: {type(e).__name__}: {e}")

        threads = [threading.Thread(target=run, args=(name,), daemon=True) for name in sources]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        if errors:
            raise RecordError("; ".join(errors))
        return got

    work_in_child(conn, lambda opened: {name: _open(src, opened) for name, src in sources.items()}, work)


def _open(src: Source, opened: list[Any]) -> Any:
    if isinstance(src, CanSource):
        bus = open_bus(src.bus)
        opened.append(bus)

        def read_can(out: list, until: float, count: int | None, stop: Any) -> None:
            while time.monotonic() < until and not stop.is_set() and (count is None or len(out) < count):
                msg = bus.recv(CAN_POLL)
                if msg is not None:
                    t = time.monotonic()
                    msg.timestamp = t  # slcan stamps wall-clock time; the schedule is monotonic
                    out.append((t, msg))
        return read_can
    port = ports.open_serial(src.url, src.baud)
    opened.append(port)
    reader = ports.TimedReader(port, src.baud)

    def read_serial(out: list, until: float, count: int | None, stop: Any) -> None:
        n = 0
        while time.monotonic() < until and not stop.is_set() and (count is None or n < count):
            data, t = reader.read()
            if data:
                out.append((t, data))
                n += len(data)
    return read_serial


# -- comparison ------------------------------------------------------------------------------------------
Record = Sequence[tuple[float, Any]]  # (t, bytes) reads, (t, can.Message), or decoded Frames


def compare(schedule: Mapping[str, Record], received: Mapping[str, Record],
            bauds: Mapping[str, int] | None = None) -> dict[str, Any]:
    """Per device (``schedule``'s keys: registry names, or any name for CAN records) frames sent,
    received, lost, duplicated and altered, and the arrival-time error of the matched frames (|received
    t - scheduled t|, us: p50, p99, max; None when nothing matched). ``bauds`` per device (default the
    registry's) spreads the times of the bytes of one read as the decoders do. Both sides on one clock."""
    devices = {}
    for name, sent_record in schedule.items():
        baud = (bauds or {}).get(name)
        sent = _items(name, sent_record, baud)
        got = _items(name, received.get(name, ()), baud)
        devices[name] = _match(sent, got)
    return {"devices": devices}


def _items(name: str, rec: Record, baud: int | None) -> list[tuple[float | None, str]]:
    """(t, content key) of each frame in a record, in order."""
    rec = list(rec)
    if rec and isinstance(rec[0], Frame):
        return [(f.t, _key(f)) for f in rec]
    if rec and isinstance(rec[0][1], can.Message):
        return [(t, _can_key(m)) for t, m in rec]
    return [(f.t, _key(f)) for f in decode(name, rec, baud)]


def decode(device: str, reads: Sequence[tuple[float, bytes]], baud: int | None = None) -> list[Frame]:
    """The frames in a device's ``(t, bytes)`` reads, by the registry decoder at ``baud`` (default the
    registry's), each stamped with its first byte's time."""
    decoder = registry.get(device).decoder(baud)
    frames: list[Frame] = []
    for t, data in reads:
        frames += decoder.feed(data, t)
    return frames + decoder.finish()


def _key(frame: Frame) -> str:
    return repr(dataclasses.replace(frame, t=None))  # repr: exact floats, and frames hold dicts (unhashable)


def _can_key(m: can.Message) -> str:
    return repr((m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_error_frame, m.is_fd, m.dlc,
                 bytes(m.data)))


def _match(sent: list[tuple[float | None, str]], got: list[tuple[float | None, str]]) -> dict[str, Any]:
    """Walk both in order. Where they differ, the side whose frame reappears sooner on the other side
    has the gap: sent frames skipped are lost; received frames skipped are duplicated (a copy of a sent
    frame) or altered (never sent). Neither reappearing within ``REALIGN`` frames: altered in place. Runs
    of identical frames (a compass at rest) are matched in order. O(n log n)."""
    a = [k for _, k in sent]
    b = [k for _, k in got]
    where_a, where_b = _positions(a), _positions(b)
    sent_keys = set(a)
    lost = duplicated = altered = 0
    errors: list[float] = []
    i = j = 0
    while i < len(a) and j < len(b):
        if a[i] == b[j]:
            if got[j][0] is not None and sent[i][0] is not None:
                errors.append(abs(got[j][0] - sent[i][0]))
            i += 1
            j += 1
            continue
        da = _next(where_a, b[j], i) - i  # sent frames between here and b[j]'s next appearance
        db = _next(where_b, a[i], j) - j  # received frames between here and a[i]'s
        if min(da, db) > REALIGN:
            altered += 1
            i += 1
            j += 1
        elif da <= db:
            lost += da
            i += da
        else:
            copies = sum(1 for k in b[j:j + db] if k in sent_keys)
            duplicated += copies
            altered += db - copies
            j += db
    lost += len(a) - i
    copies = sum(1 for k in b[j:] if k in sent_keys)
    duplicated += copies
    altered += len(b) - j - copies
    us = np.array(errors) * 1e6
    error_us = ({"p50": None, "p99": None, "max": None} if not len(us) else
                {"p50": round(float(np.percentile(us, 50)), 1), "p99": round(float(np.percentile(us, 99)), 1),
                 "max": round(float(us.max()), 1)})
    return {"sent": len(sent), "received": len(got), "lost": lost, "duplicated": duplicated,
            "altered": altered, "error_us": error_us}


def _positions(keys: list[str]) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for n, k in enumerate(keys):
        out.setdefault(k, []).append(n)
    return out


def _next(where: dict[str, list[int]], key: str, start: int) -> int:
    """The first index >= start holding ``key``; a very large number when there is none."""
    pos = where.get(key, ())
    n = bisect.bisect_left(pos, start)
    return pos[n] if n < len(pos) else NEVER


def table(result: Mapping[str, Any]) -> str:
    """``compare``'s result as a text table, one device a line."""
    lines = [f"{'device':<12}{'sent':>7}{'recv':>7}{'lost':>6}{'dup':>5}{'alt':>5}"
             f"{'p50 us':>10}{'p99 us':>10}{'max us':>10}"]
    for name, d in result["devices"].items():
        e = d["error_us"]
        cells = "".join(f"{'-' if e[q] is None else format(e[q], '.0f'):>10}" for q in ("p50", "p99", "max"))
        lines.append(f"{name:<12}{d['sent']:>7}{d['received']:>7}{d['lost']:>6}{d['duplicated']:>5}"
                     f"{d['altered']:>5}{cells}")
    return "\n".join(lines)
