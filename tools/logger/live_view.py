"""The live view of a recording: a Foxglove WebSocket server (the ``foxglove-sdk`` package) serving the
capture's own channels with their own schemas while the logger writes them, and a ``/status`` channel
with the logger's state once a second (docs/live-view.md; Foxglove opens it as a "Foxglove WebSocket"
connection, docs/foxglove-layout.json lays out the panels).

A view never holds up the recording. The logger's loop hands each channel and message to a
``WriterTap`` (the ``tools.capture.writer.Tap`` of one capture writer), which only appends it to a
bounded queue and returns; when the queue is full its oldest message is dropped and counted. A
publisher thread of the view takes the queue and gives the messages to the SDK, whose send never waits
for a client either: each client has an outbox of its own in the SDK (``CLIENT_BACKLOG`` messages), and
when a slow or stalled client lets it fill, that client's oldest messages are dropped, the others'
untouched. The SDK does not count those drops for its caller; it logs one line when an outbox is full
(at most every 30 s), and the view counts those lines (``outbox_full`` in ``/status``).

Raw channels (``/{device}/raw``, ``/can/raw``) are not served: they have no schema, Foxglove shows
nothing of them, and the decoded channels beside them carry what they hold; leaving them out saves the
view the work of sending them. Likewise a message of a channel no client is subscribed to is not queued
at all (the SDK would drop it): with no client, or one that watches a few topics, the view costs the
logger's loop one set look-up a message and its publisher nothing.

Channels are mapped by topic: a later writer (a capture split into parts) announces the same topics
again with its own channel ids, and its tap maps them onto the channels the clients already have.
"""

from __future__ import annotations

import collections
import ipaddress
import json
import logging
import os
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tools.errors import UserError
from tools.logger.live_guard import Guard

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_ADDRESS = f"{DEFAULT_HOST}:{DEFAULT_PORT}"
SUBPROTOCOL = "foxglove.sdk.v1"  # the WebSocket subprotocol the SDK's server speaks
QUEUE = 4096  # messages waiting for the publisher at most: about 20 s of the rig's decoded channels
CLIENT_BACKLOG = 1024  # messages the SDK holds per client before it drops that client's oldest
IDLE_WAIT = 0.5  # s the publisher sleeps when nothing comes (it is woken by the first message)
# s the publisher lets messages gather after each batch, when they come one by one (a view of streams
# that are not recorded, tools.logger.live_feed): one wake of it (and of the SDK's sender) per batch
# instead of one per message saves CPU, for at most this much more delay. The logger's loop hands its
# messages over in bursts instead (``bursts``, ``release``): one wake a burst, no wait
BATCH_WAIT = 0.01
CLOSE_TIMEOUT = 2.0  # s the publisher may take to send what is queued when the view closes
STATUS_TOPIC = "/status"
STATUS_SCHEMA = {
    "title": "navhil.Status",
    "type": "object",
    "description": "the logger's state, once a second (docs/live-view.md)",
    "properties": {
        "uptime_s": {"type": "number", "description": "seconds since the logger started its view"},
        "file": {"type": "string", "description": "the capture being written"},
        "size_bytes": {"type": "integer"},
        "free_bytes": {"type": "integer", "description": "free space where the capture is written"},
        "fix": {"type": "string", "description": "the GPS fix: mode and satellites"},
        "solutions": {"type": "integer", "description": "fused solutions so far"},
        "devices": {
            "type": "object",
            "additionalProperties": {
                "type": "object",
                "properties": {"state": {"type": "string"}, "rate_hz": {"type": "number"},
                               "frames": {"type": "integer"}, "errors": {"type": "integer"}}}},
        "view": {
            "type": "object",
            "properties": {"clients": {"type": "integer"}, "subscriptions": {"type": "integer"},
                           "queued": {"type": "integer"}, "sent": {"type": "integer"},
                           "dropped": {"type": "integer"}, "outbox_full": {"type": "integer"},
                           "client_errors": {"type": "integer"},
                           "clients_dropped": {"type": "integer",
                                               "description": "clients closed for sending garbage"},
                           "publish_errors": {"type": "integer"},
                           "sdk_last": {"type": "string", "description": "the SDK's last warning"}}},
    },
}


# --- the address ---------------------------------------------------------------------------------
def parse_address(text: str, flag: str = "--live") -> tuple[str, int]:
    """``HOST:PORT``, ``[IPV6]:PORT`` or ``PORT`` alone (on 127.0.0.1) as (host, port); port 0 asks for
    any free port. UserError (naming ``flag``, the option or key it came from) when it is none of
    these."""
    bad = UserError(f"{flag} {text!r}: give HOST:PORT, e.g. {DEFAULT_ADDRESS}")
    text = text.strip()
    if text.isdigit():
        host, port = DEFAULT_HOST, text
    elif text.startswith("["):
        host, sep, rest = text[1:].partition("]")
        if not sep or not rest.startswith(":"):
            raise bad
        port = rest[1:]
    else:
        host, sep, port = text.rpartition(":")
        if not sep or ":" in host:
            raise bad
    if not host or not port.isdigit() or int(port) > 65535:
        raise bad
    return host, int(port)


def is_local(host: str) -> bool:
    """Whether ``host`` is this machine's loopback (``localhost``, 127.0.0.0/8, ::1)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_address(text: str, allow_remote: bool, flag: str = "--live",
                  allow_flag: str = "--live-allow-remote") -> tuple[str, int]:
    """The (host, port) of ``--live TEXT`` (``flag``: the option or key it came from, ``allow_flag``
    the one that allows a remote host); UserError for a host beyond this machine unless
    ``allow_remote``: the view has no access control, anyone who reaches the port sees the rig."""
    host, port = parse_address(text, flag)
    if not is_local(host) and not allow_remote:
        raise UserError(f"{flag} {text}: {host} is not this machine's loopback and the view has no access "
                        f"control; give {allow_flag} to serve it beyond this machine")
    return host, port


# --- the view ------------------------------------------------------------------------------------
class WriterTap:
    """What one ``CaptureWriter`` is given as ``tap=``: its channel ids onto the view's topics. Each
    writer has its own (``LiveView.tap``), so a later writer that numbers its channels anew maps them
    again without touching the first's."""

    def __init__(self, view: LiveView) -> None:
        self._view = view
        self._topics: dict[int, str | None] = {}

    def channel(self, channel_id: int, topic: str, message_encoding: str,
                schema: tuple[str, str, bytes] | None, metadata: Mapping[str, str]) -> None:
        if schema is None:  # raw bytes: nothing Foxglove can show (module docstring)
            self._topics[channel_id] = None
            return
        self._topics[channel_id] = topic
        self._view.announce(topic, message_encoding, schema, metadata)

    def message(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        topic = self._topics.get(channel_id)
        if topic is not None and topic in self._view.wanted:
            self._view.put(topic, log_time_ns, data)


class _Listener:
    """The SDK's callbacks: which client is subscribed to what. ``wanted`` is the topics at least one
    client is subscribed to, a new frozenset at each change (read without a lock by the logger's
    loop)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.subscriptions: dict[int, set[str]] = {}
        self.wanted: frozenset[str] = frozenset()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.subscriptions.setdefault(client.id, set()).add(channel.topic)
            self._changed()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            topics = self.subscriptions.get(client.id, set())
            topics.discard(channel.topic)
            if not topics:
                self.subscriptions.pop(client.id, None)
            self._changed()

    def _changed(self) -> None:
        self.wanted = frozenset().union(*self.subscriptions.values())

    def counts(self) -> tuple[int, int]:
        """(clients with a subscription, subscriptions)."""
        with self.lock:
            return len(self.subscriptions), sum(len(s) for s in self.subscriptions.values())


class _SdkLog(logging.Handler):
    """The SDK's own log lines (Python logging, logger ``foxglove``): counted, kept out of the logger's
    stderr. It says when a client's outbox is full (its oldest messages dropped) and when a client sent
    something the SDK could not do."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.outbox_full = 0
        self.client_errors = 0
        self.last = ""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage()
        except Exception:  # a record that cannot be formatted is not worth a line
            return
        if "outbox for client" in text:
            self.outbox_full += 1
        elif record.levelno >= logging.ERROR:
            self.client_errors += 1
        if record.levelno >= logging.WARNING or "outbox" in text:
            self.last = text


class LiveView:
    """A Foxglove WebSocket server on ``host:port`` (port 0: any free one, ``port`` says which) for one
    logger. ``tap()`` gives each capture writer its tap, ``status`` publishes the logger's state,
    ``close`` stops it. UserError when the port cannot be had (in use, not this machine's address)."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, name: str = "navhil log",
                 flag: str = "--live") -> None:
        import foxglove  # loaded only by a logger that serves a view: every other command goes without

        self._fg = foxglove
        self.host = host
        self._context = foxglove.Context()
        self._listener = _Listener()
        self._log = _SdkLog()
        sdk_logger = logging.getLogger("foxglove")
        sdk_logger.addHandler(self._log)
        sdk_logger.setLevel(logging.INFO)  # the outbox-full line is at INFO
        sdk_logger.propagate = False
        # the SDK's server on a loopback port of its own, behind the guard on the user's address
        # (tools.logger.live_guard: it closes a client that sends garbage, which the SDK cannot)
        try:
            self._server = foxglove.start_server(name=name, host="127.0.0.1", port=0, context=self._context,
                                                 server_listener=self._listener,
                                                 message_backlog_size=CLIENT_BACKLOG)
        except RuntimeError as e:
            sdk_logger.removeHandler(self._log)
            reason = str(e).split(": ", 1)[-1]
            raise UserError(f"{flag} {host}:{port}: cannot serve the view ({reason})") from None
        try:
            self._guard = Guard(host, port, self._server.port)
        except OSError as e:
            self._server.stop()
            sdk_logger.removeHandler(self._log)
            reason = e.strerror or str(e)
            raise UserError(f"{flag} {host}:{port}: cannot serve the view there ({reason})") from None
        self.port = self._guard.port
        self.started = time.monotonic()
        self._lock = threading.Lock()
        self._queue: collections.deque[tuple[str, int, bytes]] = collections.deque(maxlen=QUEUE)
        self._announced: list[tuple[str, str, tuple[str, str, bytes], dict[str, str]]] = []
        self._wake = threading.Event()
        self._closing = False  # the publisher leaves once the queue is empty
        self._closed = False
        self._channels: dict[str, tuple[Any, tuple[str, tuple[str, str, bytes]]]] = {}
        # set by a caller that hands messages over in bursts and calls ``release`` after each (the
        # logger's loop): the publisher is then woken once a burst and lets nothing gather
        self.bursts = False
        self.sent = 0
        self.dropped = 0
        self.publish_errors = 0
        self._frames: dict[str, int] = {}
        self._t_status: float | None = None
        self.announce(STATUS_TOPIC, "json",
                      ("navhil.Status", "jsonschema", json.dumps(STATUS_SCHEMA).encode()), {})
        self._thread = threading.Thread(target=self._publish, name="live-view", daemon=True)
        self._thread.start()

    @property
    def wanted(self) -> frozenset[str]:
        """The topics some client is subscribed to now: only their messages are queued."""
        return self._listener.wanted

    @property
    def watched(self) -> bool:
        """Whether any client is subscribed to anything: the logger hands reads on at ``LIVE_PACE``
        only then (``tools.logger.recorder``)."""
        return bool(self._listener.wanted)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def tap(self) -> WriterTap:
        """A tap for one more capture writer."""
        return WriterTap(self)

    # --- what the logger's loop calls: each returns at once -----------------------------------------
    def announce(self, topic: str, encoding: str, schema: tuple[str, str, bytes],
                 metadata: Mapping[str, str]) -> None:
        """A channel the clients are offered (again, for a later writer: harmless)."""
        with self._lock:
            self._announced.append((topic, encoding, schema, dict(metadata)))
        self._wake.set()

    def put(self, topic: str, log_time_ns: int, data: bytes) -> None:
        """One message for the clients; when the queue is full its oldest is dropped, and counted."""
        with self._lock:
            if len(self._queue) == QUEUE:
                self.dropped += 1
            wake = not self._queue and not self.bursts
            self._queue.append((topic, log_time_ns, data))
        if wake:
            self._wake.set()

    def release(self) -> None:
        """The end of a burst of ``put`` (with ``bursts`` set): the publisher takes what is queued."""
        if self._queue:
            self._wake.set()

    def status(self, t: float, file: str | Path | None, size: int, devices: Mapping[str, Any], fix: str,
               solutions: int) -> dict[str, Any]:
        """Publish the logger's state at ``t`` (monotonic s) on ``/status``: the capture and its size
        (bytes), the free space beside it, per device (``tools.logger.status.DeviceState``) its state,
        frame rate since the last call, frames and decoder errors, the fix text and the solutions so
        far, and the view's own counts. With no capture (``file`` None: a view of streams that are not
        recorded, ``tools.logger.live_feed``) ``file``, ``size_bytes`` and ``free_bytes`` are left out.
        Returns what it published."""
        dt = max(t - (self.started if self._t_status is None else self._t_status), 1e-9)
        per_device = {}
        for name, d in devices.items():
            rate = (d.frames - self._frames.get(name, 0)) / dt
            self._frames[name] = d.frames
            per_device[name] = {"state": d.state, "rate_hz": round(rate, 2), "frames": d.frames,
                                "errors": d.errors}
        self._t_status = t
        out: dict[str, Any] = {"uptime_s": round(t - self.started, 3)}
        if file is not None:
            try:
                st = os.statvfs(Path(file).parent)
                free = st.f_bavail * st.f_frsize
            except OSError:
                free = -1
            out.update({"file": str(file), "size_bytes": int(size), "free_bytes": int(free)})
        out.update({"fix": fix, "solutions": int(solutions), "devices": per_device,
                    "view": {**self.counts(), "sdk_last": self._log.last}})
        if STATUS_TOPIC in self._listener.wanted:
            self.put(STATUS_TOPIC, time.time_ns(), json.dumps(out).encode())
        return out

    def counts(self) -> dict[str, int]:
        """The view's counts: clients connected, subscriptions, messages queued, sent to the SDK and
        dropped from the queue, the SDK's outbox-full lines, protocol errors of clients and messages
        the SDK refused."""
        _, subscriptions = self._listener.counts()
        with self._lock:
            queued = len(self._queue)
        return {"clients": len(self._guard.clients), "subscriptions": subscriptions, "queued": queued,
                "sent": self.sent, "dropped": self.dropped, "outbox_full": self._log.outbox_full,
                "client_errors": self._log.client_errors, "clients_dropped": self._guard.dropped,
                "publish_errors": self.publish_errors}

    def close(self) -> None:
        """Send what is queued (up to ``CLOSE_TIMEOUT``), then stop the server. Idempotent."""
        if self._closed:
            return
        self._closed = self._closing = True
        self._wake.set()
        self._thread.join(CLOSE_TIMEOUT)
        try:
            self._guard.close()
            self._server.stop()
        finally:
            logging.getLogger("foxglove").removeHandler(self._log)

    # --- the publisher thread ------------------------------------------------------------------------
    def _publish(self) -> None:
        while True:
            self._wake.wait(IDLE_WAIT)
            self._wake.clear()
            with self._lock:
                announced, self._announced = self._announced, []
                batch, self._queue = self._queue, collections.deque(maxlen=QUEUE)
            for item in announced:
                self._channel(*item)
            for topic, t_ns, data in batch:
                entry = self._channels.get(topic)
                if entry is None:
                    continue
                try:
                    entry[0].log(data, log_time=t_ns)
                    self.sent += 1
                except Exception as e:  # the SDK refused one message: the view goes on with the next
                    self.publish_errors += 1
                    self._log.last = f"{type(e).__name__}: {e}"
            if self._closing and not batch and not announced:
                return
            if BATCH_WAIT > 0 and not self._closing and not self.bursts:
                time.sleep(BATCH_WAIT)

    def _channel(self, topic: str, encoding: str, schema: tuple[str, str, bytes],
                 metadata: dict[str, str]) -> None:
        """The SDK channel of ``topic``: made at its first announcement, kept when a later writer
        announces it alike, made anew when the encoding or schema changed."""
        key = (encoding, schema)
        old = self._channels.get(topic)
        if old is not None:
            if old[1] == key:
                return
            old[0].close()
        name, schema_encoding, data = schema
        fg = self._fg
        channel = fg.Channel(topic, message_encoding=encoding, context=self._context, metadata=metadata,
                             schema=fg.Schema(name=name, encoding=schema_encoding, data=data))
        self._channels[topic] = (channel, key)
