"""A Foxglove WebSocket client for the tests and the benchmark, on the ``websockets`` package: it speaks
the protocol the way the Foxglove app does (the SDK's subprotocol, JSON control messages, binary message
data), keeps what the server advertised, subscribes by topic and decodes protobuf messages with the
schema the server sent (a FileDescriptorSet), nothing of navhil's own schema code."""

from __future__ import annotations

import base64
import json
import signal
import struct
import subprocess
import time
from dataclasses import dataclass
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool
from google.protobuf.message_factory import GetMessageClass
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tools.logger.live_view import SUBPROTOCOL

RESUBSCRIBE = 10  # times a client subscribes again to a channel the server called unknown
OP_MESSAGE_DATA = 0x01  # binary: subscription id u32, log time u64 ns, payload (little-endian)


@dataclass
class Received:
    topic: str
    log_time_ns: int
    data: bytes
    t_recv_ns: int  # time.time_ns() when it arrived


def message_class(schema_name: str, schema_b64: str) -> Any:
    """The protobuf class of ``schema_name`` from an advertised FileDescriptorSet (base64)."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    while pending:  # a file goes in once the files it imports are in
        progress = False
        for f in list(pending):
            try:
                pool.Add(f)
            except TypeError:
                continue
            pending.remove(f)
            progress = True
        if not progress:
            raise ValueError(f"cannot build {schema_name}: unresolved imports in {[f.name for f in pending]}")
    return GetMessageClass(pool.FindMessageTypeByName(schema_name))


class Client:
    """One client of ``ws://host:port``. ``channels``: topic -> the advertise entry (the latest)."""

    def __init__(self, port: int, host: str = "127.0.0.1", timeout: float = 30.0) -> None:
        self.ws = connect(f"ws://{host}:{port}", subprotocols=[SUBPROTOCOL], max_size=None,
                          open_timeout=timeout).__enter__()  # closed by close
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[str, dict[str, Any]] = {}
        self.statuses: list[dict[str, Any]] = []
        self._subs: dict[int, str] = {}
        self._next_sub = 1
        self._retried = 0

    def close(self) -> None:
        self.ws.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _handle(self, raw: str | bytes) -> Received | None:
        if isinstance(raw, str):
            msg = json.loads(raw)
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["topic"]] = ch
            elif msg["op"] == "status":
                self.statuses.append(msg)
                self._resubscribe(msg)
            return None
        if raw[0] != OP_MESSAGE_DATA:
            return None
        sub, t = struct.unpack_from("<IQ", raw, 1)
        topic = self._subs.get(sub)
        return None if topic is None else Received(topic, t, bytes(raw[13:]), time.time_ns())

    def recv(self, timeout: float) -> Received | None:
        """The next message data within ``timeout`` s (control messages are taken in on the way), or
        None when none came."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                raw = self.ws.recv(timeout=left)
            except TimeoutError:
                return None
            got = self._handle(raw)
            if got is not None:
                return got
        return None

    def wait_for_topics(self, topics: list[str], timeout: float) -> None:
        """Until every topic of ``topics`` is advertised; AssertionError after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not set(topics) <= set(self.channels):
            left = deadline - time.monotonic()
            assert left > 0, f"not advertised in {timeout} s: {sorted(set(topics) - set(self.channels))}"
            try:
                self._handle(self.ws.recv(timeout=left))
            except TimeoutError:
                pass

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for topic in topics:
            sub = self._next_sub
            self._next_sub += 1
            self._subs[sub] = topic
            subs.append({"id": sub, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _resubscribe(self, status: dict[str, Any]) -> None:
        """Subscribe once more to a channel the server just advertised and then called unknown: the
        SDK (0.30.3) can take a subscription that comes within moments of the advertisement before it
        has the channel on its list for this client, as a client that subscribes at once finds."""
        text = str(status.get("message", ""))
        if not text.startswith("Unknown channel ID: ") or self._retried >= RESUBSCRIBE:
            return
        channel_id = int(text.rsplit(" ", 1)[1])
        subs = [{"id": sub, "channelId": channel_id} for sub, topic in self._subs.items()
                if self.channels.get(topic, {}).get("id") == channel_id]
        if subs:
            self._retried += 1
            time.sleep(0.05)
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def decoder(self, topic: str) -> Any:
        """A function from a message's bytes to the object: protobuf by the advertised schema, JSON
        parsed."""
        ch = self.channels[topic]
        if ch["encoding"] == "json":
            return json.loads
        cls = message_class(ch["schemaName"], ch["schema"])
        return cls.FromString

    def closed(self, timeout: float) -> bool:
        """Whether the server closes this connection within ``timeout`` s (messages are read and
        dropped meanwhile)."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                self.ws.recv(timeout=left)
            except TimeoutError:
                return False
            except ConnectionClosed:
                return True
        return False


def interrupt(proc: subprocess.Popen, timeout: float) -> int:
    """Ctrl-C to a navhil process (unless it has ended) and its exit code, waited for up to
    ``timeout`` s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    return proc.wait(timeout)
