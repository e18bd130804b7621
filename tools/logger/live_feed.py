"""The live view of streams that are not being recorded: the simulated rig's devices (``navhil simulate
--live --view``) and a replay's stimulus as it is sent (``navhil replay --live``).

A ``Feed`` is given each device's bytes and each CAN frame at the moment they go on the line, and
passes them through the logger's own step functions (``tools.logger.recorder.Recorder`` on a
``tools.capture.writer.FeedWriter``: a capture writer with no file whose channels and messages go
only to the view's tap), so the view serves the decoded ``/imu``, ``/gps/fix``, ``/compass/heading``,
``/{device}/messages`` ... with the capture's own schemas, byte for byte what a capture would hold,
and a ``/status`` once a second (devices, frames, decoder errors, the fix; no file).

Times: a source gives monotonic seconds; the messages' log times are the POSIX ns of those instants,
as a logger on the same machine would stamp them.

The feed's callers are the sources' own threads (a relay of the devices' processes, the replay's
follower); a lock keeps the decoders to one at a time. The view's tap only queues, so a feed never
waits for a client.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Mapping
from typing import Any

from drivers.frames import Frame
from tools.capture import CAN_DEVICE
from tools.capture.writer import FeedWriter
from tools.logger.live_view import LiveView
from tools.logger.status import DeviceState, decoder_errors

STATUS_EVERY = 1.0  # s between /status messages
SILENT_AFTER = 3.0  # s without a byte from a device before /status calls it silent


class Feed:
    """What ``view`` serves of devices ``bauds`` (device -> baud of its line) and, with ``can``, a CAN
    bus: ``read`` and ``can_frame`` take what is sent, ``start`` publishes ``/status`` once a second
    from a thread of its own until ``close``."""

    def __init__(self, view: LiveView, bauds: Mapping[str, int], can: bool = False) -> None:
        from tools.logger.recorder import Recorder

        self.view = view
        # log time = the POSIX time of a monotonic instant
        self.origin_ns = time.time_ns() - time.monotonic_ns()
        self.writer = FeedWriter(view.tap(), self.origin_ns)
        self.recorder = Recorder(self.writer, dict(bauds))
        self.can = can
        self._lock = threading.Lock()
        self._last: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error = ""  # the first exception a source's bytes raised in the decoders, if any

    def read(self, device: str, t: float, data: bytes) -> None:
        """``data`` went out on ``device``'s line from monotonic ``t`` (s)."""
        if device not in self.recorder.decoders or not data:
            return
        with self._lock:
            self._last[device] = t
            try:
                self.recorder.raw(device, t, bytes(data))
            except Exception as e:  # the view must never stop its source: noted, the next bytes go on
                self.error = self.error or f"{type(e).__name__}: {e}"

    def sent(self, name: str, t: float, item: Any) -> None:
        """What went out at monotonic ``t`` on port ``name``: a device's bytes, or a CAN frame on the bus
        (``CAN_DEVICE``); the shape of ``firmware_sim.rig.LiveSim.run``'s ``on_sent``."""
        if name == CAN_DEVICE:
            self.can_frame(t, item)
        else:
            self.read(name, t, item)

    def can_frame(self, t: float, msg: Any) -> None:
        """A CAN frame went on the bus at monotonic ``t`` (s)."""
        with self._lock:
            self._last[CAN_DEVICE] = t
            try:
                self.recorder.can(t, msg)
            except Exception as e:
                self.error = self.error or f"{type(e).__name__}: {e}"

    def frame(self, f: Frame) -> None:
        """A frame of the source's own (a replay's unit output) onto its channel."""
        with self._lock:
            try:
                self.writer.frame(f)
            except Exception as e:
                self.error = self.error or f"{type(e).__name__}: {e}"

    def device_states(self, now: float) -> dict[str, DeviceState]:
        """Per device (and the bus) frames so far, decoder errors, and ``ok`` or ``silent``."""
        with self._lock:
            rec = self.recorder
            out = {}
            for d, dec in rec.decoders.items():
                state = "ok" if now - self._last.get(d, -1e9) < SILENT_AFTER else "silent"
                out[d] = DeviceState(rec.frames.get(d, 0), decoder_errors(dec.stats), state)
            if self.can:
                state = "ok" if now - self._last.get(CAN_DEVICE, -1e9) < SILENT_AFTER else "silent"
                out[CAN_DEVICE] = DeviceState(rec.frames.get(CAN_DEVICE, 0), decoder_errors(rec.j1939.stats),
                                              state)
            return out

    def status(self, now: float | None = None) -> dict[str, Any]:
        """Publish ``/status`` now; returns what was published."""
        now = time.monotonic() if now is None else now
        states = self.device_states(now)
        with self._lock:
            fix = self.recorder.fix_text()
        return self.view.status(now, None, 0, states, fix, 0)

    def start(self) -> None:
        """``/status`` once a second from now until ``close``."""
        self._thread = threading.Thread(target=self._status_loop, name="live-feed-status", daemon=True)
        self._thread.start()

    def _status_loop(self) -> None:
        while not self._stop.wait(STATUS_EVERY):
            self.status()

    def close(self) -> None:
        """Stop the status thread and give the view the frames the decoders still hold."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2 * STATUS_EVERY)
        with self._lock:
            for dec in self.recorder.decoders.values():
                try:
                    self.writer.finish_decoder(dec)
                except Exception:  # a decoder's last bytes are not worth the caller's exit
                    pass



# --- navhil replay --live ------------------------------------------------------------------------
POLL = 0.02  # s between looks at what the replay has sent


class ReplayLive:
    """The view of a replay (``navhil replay --live``): made before the run (binding the port is the
    check that it is free), called by the bench once the stimulus starts (``tools.bench.run.Options.
    live``), closed after the run. A thread follows the stimulus's shared counts of items sent per port
    (``hil.stimulus.Stimulus.progress``) and gives each new item to a ``Feed`` at its due time on the
    run's clock (the stimulus sends it then, late by at most what its status line reports); the unit's
    own CAN output (``out-can``), when the bench reads it, goes to ``/out-can/messages`` as each frame's
    parameter group and candump text, as in ``RESULT.mcap``. The devices' answers to the unit's
    commands are not seen until the run ends, so the view leaves them out."""

    def __init__(self, address: tuple[str, int]) -> None:
        self.view = LiveView(*address, name="navhil replay")
        self.feed: Feed | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def serve(cls, text: str | None, allow_remote: bool) -> ReplayLive | None:
        """The view ``--live TEXT`` asks for (None without it); UserError for a bad or taken address."""
        from tools.errors import UserError
        from tools.logger.live_view import check_address

        if allow_remote and text is None:
            raise UserError("--live-allow-remote needs --live")
        if text is None:
            return None
        live = cls(check_address(text, allow_remote))
        print(f"replay: live view on {live.view.url} (Foxglove: open connection, Foxglove WebSocket; layout "
              "docs/foxglove-layout.json)", file=sys.stderr, flush=True)
        return live

    def __call__(self, sim: Any, prepared: Any, readers: Mapping[str, Any], t0: float) -> None:
        serial = {p.name: prepared.bauds[p.name] for p in sim.ports if p.name != CAN_DEVICE}
        self.feed = Feed(self.view, serial, can=any(p.name == CAN_DEVICE for p in sim.ports))
        self.feed.start()
        self._thread = threading.Thread(target=self._follow, args=(sim, readers, t0), name="live-replay",
                                        daemon=True)
        self._thread.start()

    def _follow(self, sim: Any, readers: Mapping[str, Any], t0: float) -> None:
        assert self.feed is not None
        ports = list(sim.ports)
        # the items a port sends, in order within a loop: a serial port skips empty ones
        sent_items = [[i for i, (_, x) in enumerate(p.schedule) if p.name == CAN_DEVICE or x] for p in ports]
        done = [0] * len(ports)
        out = {name: 0 for name in readers}
        while True:
            stopping = self._stop.is_set()
            for k, port in enumerate(ports):
                n = int(sim.progress[2 * k])
                items = sent_items[k]
                while done[k] < n and items:
                    loop, j = divmod(done[k], len(items))
                    t, x = port.schedule[items[j]]
                    due = t0 + (t - sim.origin + loop * sim.span) / sim.speed
                    self.feed.sent(port.name, due, x)
                    done[k] += 1
            for name, r in readers.items():
                got = r.got
                for t, m in got[out[name]:len(got)]:
                    self._output(name, t, m)
                out[name] = len(got)
            if stopping:
                return
            self._stop.wait(POLL)

    def _output(self, name: str, t: float, m: Any) -> None:
        from drivers.frames import MessageFrame
        from drivers.j1939.codec import DB
        from tools.capture.codecs import can_text

        assert self.feed is not None
        group = "can"  # the J1939 parameter group by the shipped DBC, when it has one
        if not m.is_error_frame and m.is_extended_id:
            try:
                group = DB.get_message_by_frame_id(m.arbitration_id).name
            except KeyError:
                pass
        f = MessageFrame(name, group, t, {
            "candump": can_text(m).decode(), "id": m.arbitration_id, "hex": bytes(m.data).hex()})
        self.feed.frame(f)

    def close(self) -> None:
        """Give the view what was sent last, then stop it."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        if self.feed is not None:
            self.feed.close()
            if self.feed.error:
                print(f"replay: the live view met an error and went on: {self.feed.error}", file=sys.stderr)
        self.view.close()

    def __enter__(self) -> ReplayLive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
