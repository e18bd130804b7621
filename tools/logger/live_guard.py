"""The live view's front door: a relay that drops a client which sends what is not a Foxglove WebSocket
message.

The SDK's server answers a client's garbage with an error status and keeps the connection, and its
Python API cannot close one client. So the view's SDK server listens on a loopback port of its own, and
this relay listens on the address the user gave: each client gets a connection of its own to the SDK
server. The client's opening handshake (an HTTP upgrade request) goes to the SDK as it came and the SDK's
answer back, so the SDK negotiates the subprotocol as with a client of its own; a connection whose first
bytes are no WebSocket upgrade request is answered 400 and closed. The request goes without its
``Sec-WebSocket-Extensions``, so no extension (compression) is agreed and every frame can be read as
sent. From then on the relay passes bytes, not messages: what the SDK sends goes to the client as it
comes, unparsed but for the frame boundaries (its frame headers), which is the view's whole stream and
costs one read and one write per batch of frames. What a client sends is parsed into frames by the
``websockets`` library's protocol layer (masking, lengths, opcodes, ``MESSAGE_LIMIT``; a frame it
refuses closes the client with the library's close code), and a message (text or binary, its fragments
put together) that is not a protocol message at all (text that is not a JSON object with a string
``op``, a binary message whose opcode is not a client opcode) closes that client (close code 1008,
policy violation); either close goes at the end of the frame the SDK was sending, and the client is
counted in ``dropped``. Every other frame goes to the SDK as it came (masked anew). What a
well-formed message asks for is the SDK's to judge.

Backpressure is kept: a client that reads slowly makes its relay wait to send, the relay then stops
reading its SDK connection, and the SDK drops that connection's oldest messages as it does for a slow
client of its own. Nothing here touches the recording: the relay runs on an event loop in a thread of its
own.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import struct
import threading
from typing import Any

from websockets.frames import Frame, Opcode
from websockets.protocol import Protocol, Side

# the WebSocket subprotocols a Foxglove client asks for (the SDK's own, and the protocol's first name)
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
CLIENT_BINARY_OPCODES = frozenset({0x01, 0x02})  # client message data, service call request
POLICY_VIOLATION = 1008
CLOSE_TIMEOUT = 2.0  # s the relay may take to close its connections when the view closes
HANDSHAKE_TIMEOUT = 10.0  # s a client and the SDK may take over the opening handshake
HEAD_LIMIT = 65536  # bytes an opening handshake may hold
READ = 65536  # bytes taken from a connection at a time
MESSAGE_LIMIT = 4 << 20  # bytes a client's message may hold (a Foxglove client's requests are small)
BAD_REQUEST = b"HTTP/1.1 400 Bad Request\r\nConnection: close\r\nContent-Length: 0\r\n\r\n"
UNAVAILABLE = b"HTTP/1.1 503 Service Unavailable\r\nConnection: close\r\nContent-Length: 0\r\n\r\n"


def is_protocol_message(frame: str | bytes) -> bool:
    """``frame`` from a client has the form of a Foxglove WebSocket message (its content is the SDK's to
    judge)."""
    if isinstance(frame, bytes):
        return len(frame) > 0 and frame[0] in CLIENT_BINARY_OPCODES
    try:
        message = json.loads(frame)
    except ValueError:
        return False
    return isinstance(message, dict) and isinstance(message.get("op"), str)


def is_upgrade(head: bytes) -> bool:
    """Whether an HTTP request head asks for a WebSocket (RFC 6455 section 4.1: GET, ``Upgrade:
    websocket``, a ``Sec-WebSocket-Key``)."""
    lines = head.decode("latin-1").split("\r\n")
    if not lines[0].startswith("GET ") or not lines[0].endswith(" HTTP/1.1"):
        return False
    fields = {}
    for line in lines[1:]:
        name, sep, value = line.partition(":")
        if sep:
            fields[name.strip().lower()] = value.strip().lower()
    return "websocket" in fields.get("upgrade", "") and bool(fields.get("sec-websocket-key"))


def without_extensions(head: bytes) -> bytes:
    """The request head without its ``Sec-WebSocket-Extensions`` fields: the SDK then agrees none."""
    lines = head.split(b"\r\n")
    return b"\r\n".join(line for line in lines
                         if not line.lower().startswith(b"sec-websocket-extensions:"))


def frame_size(data: bytes | bytearray) -> int | None:
    """Header plus payload length of the WebSocket frame at the start of ``data``, or None when its header
    is not all there yet."""
    if len(data) < 2:
        return None
    n = data[1] & 0x7F
    head = 2 + (4 if data[1] & 0x80 else 0)
    if n == 126:
        if len(data) < 4:
            return None
        n, head = struct.unpack_from("!H", data, 2)[0], head + 2
    elif n == 127:
        if len(data) < 10:
            return None
        n, head = struct.unpack_from("!Q", data, 2)[0], head + 8
    return head + n


def close_frame(code: int, reason: str) -> bytes:
    """A server's close frame (unmasked)."""
    body = struct.pack("!H", code) + reason.encode()[:123]
    return bytes([0x88, len(body)]) + body


class _Down:
    """The SDK's bytes to the client, with where its frames end: a close of the relay's own goes in
    between two frames."""

    def __init__(self, up: asyncio.StreamReader, client: asyncio.StreamWriter) -> None:
        self.up = up
        self.client = client
        self.left = 0  # bytes of the current frame still to pass
        self.head = b""  # the start of a header passed on but not yet whole

    @property
    def between_frames(self) -> bool:
        return not self.left and not self.head

    def _passed(self, data: bytes) -> None:
        i, n = 0, len(data)
        while i < n:
            if self.left:
                step = min(self.left, n - i)
                self.left -= step
                i += step
                continue
            head = self.head + data[i:i + 14]
            size = frame_size(head)
            if size is None:
                self.head = head
                return
            self.left = size - len(self.head)
            self.head = b""

    async def run(self, until_between: bool = False) -> None:
        """Pass on what the SDK sends until it ends (or, ``until_between``, to the end of the frame being
        passed)."""
        while not (until_between and self.between_frames):
            data = await self.up.read(min(self.left, READ) if until_between and self.left else READ)
            if not data:
                return
            self.client.write(data)
            self._passed(data)
            await self.client.drain()


class Guard:
    """Listen on ``host:port`` (0: any free port; ``port`` after) and relay each client to the
    WebSocket server on ``127.0.0.1:upstream``. Raises OSError when the address cannot be served."""

    def __init__(self, host: str, port: int, upstream: int) -> None:
        self.upstream = upstream
        self.dropped = 0  # clients closed for sending what is not a protocol message
        self.clients: set[Any] = set()  # the clients connected now, by their address
        self.last_dropped = ""  # what the last of them sent, shortened
        self._tasks: set[asyncio.Task] = set()
        self._loop = asyncio.new_event_loop()
        try:
            self._server = self._loop.run_until_complete(
                asyncio.start_server(self._relay, host, port, limit=HEAD_LIMIT))
        except BaseException:
            self._loop.close()
            raise
        self.port = int(self._server.sockets[0].getsockname()[1])
        self._thread = threading.Thread(target=self._loop.run_forever, name="live-view-guard", daemon=True)
        self._thread.start()

    async def _relay(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        up_writer: asyncio.StreamWriter | None = None
        try:
            up, up_writer = await self._handshake(reader, writer)
            if up is None:
                return
            peer = writer.get_extra_info("peername")
            self.clients.add(peer)
            try:
                assert up_writer is not None
                await self._pass(reader, writer, up, up_writer)
            finally:
                self.clients.discard(peer)
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError):
            pass
        finally:
            self._tasks.discard(task)
            for w in (up_writer, writer):
                if w is not None:
                    w.close()

    async def _handshake(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
                         ) -> tuple[asyncio.StreamReader | None, asyncio.StreamWriter | None]:
        """The client's upgrade request to the SDK and its answer back; (None, ...) when the connection
        goes no further."""
        head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HANDSHAKE_TIMEOUT)
        if not is_upgrade(head):
            writer.write(BAD_REQUEST)
            await writer.drain()
            return None, None
        try:
            up, up_writer = await asyncio.wait_for(asyncio.open_connection("127.0.0.1", self.upstream,
                                                                           limit=HEAD_LIMIT),
                                                   HANDSHAKE_TIMEOUT)
        except (OSError, TimeoutError):
            writer.write(UNAVAILABLE)
            await writer.drain()
            return None, None
        up_writer.write(without_extensions(head))
        answer = await asyncio.wait_for(up.readuntil(b"\r\n\r\n"), HANDSHAKE_TIMEOUT)
        writer.write(answer)
        await writer.drain()
        if answer.split(b" ", 2)[1:2] != [b"101"]:
            return None, up_writer
        return up, up_writer

    async def _pass(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter,
                    up: asyncio.StreamReader, up_writer: asyncio.StreamWriter) -> None:
        """Both ways until either side ends, or the client sends garbage."""
        down = _Down(up, writer)
        down_task = asyncio.ensure_future(down.run())
        up_task = asyncio.ensure_future(self._pass_up(reader, up_writer))
        try:
            await asyncio.wait({down_task, up_task}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in (down_task, up_task):
                t.cancel()
            for t in (down_task, up_task):
                with contextlib.suppress(BaseException):
                    await t
        close = None
        if up_task.done() and not up_task.cancelled() and up_task.exception() is None:
            close = up_task.result()
        if close is not None:
            # garbage from the client: the frame the SDK is sending finished, then a close of our own
            with contextlib.suppress(OSError, TimeoutError, asyncio.IncompleteReadError):
                await asyncio.wait_for(down.run(until_between=True), CLOSE_TIMEOUT)
            if down.between_frames:
                writer.write(close)
                with contextlib.suppress(OSError, TimeoutError):
                    await asyncio.wait_for(writer.drain(), CLOSE_TIMEOUT)

    async def _pass_up(self, reader: asyncio.StreamReader, up_writer: asyncio.StreamWriter) -> bytes | None:
        """The client's frames to the SDK until the client ends (None) or sends what is no protocol
        message: then the close frame to send it."""
        parser = Protocol(Side.SERVER, max_size=MESSAGE_LIMIT)
        held: list[Frame] = []  # the frames of a message not yet whole
        while True:
            data = await reader.read(READ)
            if not data:
                return None
            parser.receive_data(data)
            for frame in parser.events_received():
                if not isinstance(frame, Frame):  # an OPEN protocol yields only frames
                    continue
                if frame.opcode in (Opcode.CLOSE, Opcode.PING, Opcode.PONG):
                    up_writer.write(frame.serialize(mask=True))
                    continue
                held.append(frame)
                if not frame.fin:  # more fragments to come
                    continue
                message = b"".join(f.data for f in held)
                text: str | bytes = message
                if held[0].opcode is Opcode.TEXT:
                    try:
                        text = message.decode()
                    except UnicodeDecodeError:
                        text = ""
                if not is_protocol_message(text):
                    self._drop(repr(text[:40]))
                    return close_frame(POLICY_VIOLATION, "not a Foxglove WebSocket message")
                for f in held:
                    up_writer.write(f.serialize(mask=True))
                held = []
            if parser.parser_exc is not None:  # a frame the library refuses: its own close frame
                self._drop(repr(parser.parser_exc)[:40])
                return parser.data_to_send()[0]
            await up_writer.drain()

    def _drop(self, what: str) -> None:
        self.dropped += 1
        self.last_dropped = what

    def close(self) -> None:
        """Close every client's relay and stop listening."""
        async def shut() -> None:
            self._server.close()
            for task in list(self._tasks):
                task.cancel()
            await self._server.wait_closed()

        if self._loop.is_closed():
            return
        try:
            asyncio.run_coroutine_threadsafe(shut(), self._loop).result(CLOSE_TIMEOUT * 3)
        except (TimeoutError, RuntimeError):
            pass
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(CLOSE_TIMEOUT)
        if not self._thread.is_alive():
            self._loop.close()
