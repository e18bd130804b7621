"""The live view's front door: a WebSocket relay that drops a client which sends what is not a Foxglove
WebSocket message.

The SDK's server answers a client's garbage with an error status and keeps the connection, and its
Python API cannot close one client. So the view's SDK server listens on a loopback port of its own, and
this relay listens on the address the user gave: each client gets a connection of its own to the SDK
server, and every frame is passed on unchanged both ways. A frame from a client that is not a protocol
message at all (text that is not a JSON object with a string ``op``, a binary frame whose opcode is not
a client opcode) closes that client (close code 1008, policy violation), counted in ``dropped``; the
others and the recording go on. What a well-formed message asks for is the SDK's to judge.

Backpressure is kept: a client that reads slowly makes its relay wait to send, the relay then stops
reading its SDK connection, and the SDK drops that connection's oldest messages as it does for a slow
client of its own. Nothing here touches the recording: the relay runs on an event loop in a thread of its
own.
"""

from __future__ import annotations

import asyncio
import json
import threading
from typing import Any

from websockets.asyncio.client import connect
from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.typing import Subprotocol

# the WebSocket subprotocols a Foxglove client asks for (the SDK's own, and the protocol's first name)
SUBPROTOCOLS = [Subprotocol("foxglove.sdk.v1"), Subprotocol("foxglove.websocket.v1")]
CLIENT_BINARY_OPCODES = frozenset({0x01, 0x02})  # client message data, service call request
POLICY_VIOLATION = 1008
CLOSE_TIMEOUT = 2.0  # s the relay may take to close its connections when the view closes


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


class Guard:
    """Listen on ``host:port`` (0: any free port; ``port`` after) and relay each client to the
    WebSocket server on ``127.0.0.1:upstream``. Raises OSError when the address cannot be served."""

    def __init__(self, host: str, port: int, upstream: int) -> None:
        self.upstream = upstream
        self.dropped = 0  # clients closed for sending what is not a protocol message
        self.clients: set[Any] = set()  # the clients connected now, by their address
        self.last_dropped = ""  # what the last of them sent, shortened
        self._loop = asyncio.new_event_loop()
        try:
            self._server = self._loop.run_until_complete(self._serve(host, port))
        except BaseException:
            self._loop.close()
            raise
        self.port = int(self._server.sockets[0].getsockname()[1])
        self._thread = threading.Thread(target=self._loop.run_forever, name="live-view-guard", daemon=True)
        self._thread.start()

    async def _serve(self, host: str, port: int) -> Any:
        return await serve(self._relay, host, port, subprotocols=SUBPROTOCOLS, compression=None,
                           max_size=None, ping_interval=None, server_header=None)

    async def _relay(self, client: ServerConnection) -> None:
        self.clients.add(client.remote_address)
        try:
            await self._relay_to_sdk(client)
        finally:
            self.clients.discard(client.remote_address)

    async def _relay_to_sdk(self, client: ServerConnection) -> None:
        try:
            up = await connect(f"ws://127.0.0.1:{self.upstream}", proxy=None, compression=None,
                               subprotocols=[client.subprotocol or SUBPROTOCOLS[0]], max_size=None,
                               ping_interval=None, open_timeout=CLOSE_TIMEOUT * 5)
        except (OSError, TimeoutError, ConnectionClosed):
            await client.close(1011, "the view is not serving")
            return
        down = asyncio.ensure_future(self._pass_down(up, client))
        try:
            async for frame in client:
                if not is_protocol_message(frame):
                    self.dropped += 1
                    self.last_dropped = repr(frame[:40])
                    await client.close(POLICY_VIOLATION, "not a Foxglove WebSocket message")
                    break
                await up.send(frame)
        except ConnectionClosed:
            pass
        finally:
            down.cancel()
            await up.close()

    @staticmethod
    async def _pass_down(up: Any, client: ServerConnection) -> None:
        """The SDK's frames to the client, as they come; when the SDK closes, so does the client."""
        try:
            async for frame in up:
                await client.send(frame)
        except ConnectionClosed:
            pass
        await client.close()

    def close(self) -> None:
        """Close every client's relay and stop listening."""
        async def shut() -> None:
            self._server.close()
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
