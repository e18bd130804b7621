"""The live view's front door (tools.logger.live_guard) in front of a real foxglove-sdk server, reached
by real WebSocket clients: a client that sends garbage is closed, the others keep receiving."""

from __future__ import annotations

import json
import socket
import struct
import time
from collections.abc import Iterator

import pytest

from tests.live_client import Client
from tools.logger.live_guard import POLICY_VIOLATION, Guard, is_protocol_message

foxglove = pytest.importorskip("foxglove")


@pytest.fixture
def served() -> Iterator[tuple[Guard, object]]:
    """An SDK server on a free loopback port with one JSON channel, and a guard in front of it."""
    context = foxglove.Context()
    server = foxglove.start_server(name="guard test", host="127.0.0.1", port=0, context=context)
    channel = foxglove.Channel("/count", message_encoding="json", schema={"type": "object"}, context=context)
    guard = Guard("127.0.0.1", 0, server.port)
    try:
        yield guard, channel
    finally:
        guard.close()
        server.stop()


def _receive_counts(client: Client, channel: object, n: int) -> list[int]:
    got: list[int] = []
    for k in range(n * 20):
        channel.log({"k": k})  # type: ignore[attr-defined]
        m = client.recv(0.05)
        if m is not None:
            got.append(json.loads(m.data)["k"])
        if len(got) >= n:
            break
    return got


# a list is sent as the fragments of one message: it is put together before it is judged
@pytest.mark.parametrize("garbage", [b"\xff\x00 not an opcode", b"", "not json", "[1, 2]", '{"op": 7}',
                                     ["not ", "json"], [b"\xff", b"\x00"]])
def test_a_client_sending_garbage_is_closed_and_the_others_go_on(served: tuple[Guard, object],
                                                                 garbage: str | bytes) -> None:
    guard, channel = served
    with Client(guard.port) as good, Client(guard.port) as bad:
        good.wait_for_topics(["/count"], 10)
        good.subscribe(["/count"])
        assert len(_receive_counts(good, channel, 5)) == 5
        bad.wait_for_topics(["/count"], 10)
        bad.ws.send(garbage)
        assert bad.closed(10)
        assert bad.ws.close_code == POLICY_VIOLATION
        assert guard.dropped == 1
        assert len(_receive_counts(good, channel, 5)) == 5  # the well-behaved client is served on


@pytest.mark.parametrize("fragments", [1, 3])
def test_a_well_formed_message_goes_to_the_sdk(served: tuple[Guard, object], fragments: int) -> None:
    """An op the view does not offer is the SDK's to answer (an error status), not a reason to close;
    likewise sent in fragments."""
    guard, channel = served
    with Client(guard.port) as c:
        c.wait_for_topics(["/count"], 10)
        text = json.dumps({"op": "getParameters", "parameterNames": []})
        step = len(text) // fragments + 1
        c.ws.send([text[i:i + step] for i in range(0, len(text), step)] if fragments > 1 else text)
        c.subscribe(["/count"])
        assert len(_receive_counts(c, channel, 3)) == 3
        assert guard.dropped == 0


def test_the_address_in_use_is_an_error_and_close_frees_it(served: tuple[Guard, object]) -> None:
    guard, _ = served
    with pytest.raises(OSError):
        Guard("127.0.0.1", guard.port, guard.upstream)
    port = guard.port
    guard.close()
    time.sleep(0.1)
    again = Guard("127.0.0.1", port, guard.upstream)
    again.close()


def test_protocol_message_forms() -> None:
    assert is_protocol_message('{"op": "subscribe", "subscriptions": []}')
    assert is_protocol_message(b"\x01\x00\x00\x00\x00")
    assert not is_protocol_message(b"\x07")
    assert not is_protocol_message("{}")


@pytest.mark.parametrize("request_head", [b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
                                          b"hello there\r\n\r\n"])
def test_a_connection_that_is_no_websocket_is_refused_at_the_handshake(served: tuple[Guard, object],
                                                                        request_head: bytes) -> None:
    guard, _ = served
    with socket.create_connection(("127.0.0.1", guard.port), timeout=10) as s:
        s.sendall(request_head)
        answer = b""
        while chunk := s.recv(4096):
            answer += chunk
    assert answer.startswith(b"HTTP/1.1 400 ")
    assert not guard.clients


def _raw_client(port: int) -> tuple[socket.socket, bytes]:
    """A WebSocket opened by hand that offers compression: (the socket, the answer's head)."""
    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    s.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
              b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
              b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n"
              b"Sec-WebSocket-Extensions: permessage-deflate; client_max_window_bits\r\n\r\n")
    answer = b""
    while b"\r\n\r\n" not in answer:
        chunk = s.recv(4096)
        assert chunk, answer
        answer += chunk
    return s, answer


def _close_code(s: socket.socket, already: bytes) -> int | None:
    """Read what the relay sends until it closes: the code of its close frame (None: no close frame)."""
    from websockets.frames import Close, Frame, Opcode
    from websockets.protocol import Protocol, Side

    reader = Protocol(Side.CLIENT)
    reader.receive_data(already)
    code = None
    while True:
        for f in reader.events_received():
            if isinstance(f, Frame) and f.opcode is Opcode.CLOSE:
                code = Close.parse(f.data).code
        if code is not None:
            return code
        chunk = s.recv(65536)
        if not chunk:
            return None
        reader.receive_data(chunk)


def test_no_extension_is_agreed_so_every_frame_can_be_judged(served: tuple[Guard, object]) -> None:
    guard, _ = served
    s, answer = _raw_client(guard.port)
    with s:
        head, _, _ = answer.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 101 ")
        assert b"sec-websocket-extensions" not in head.lower()


@pytest.mark.parametrize("frame, code", [
    ("unmasked", 1002),  # a client's frame must be masked (RFC 6455 5.1)
    ("too big", 1009),  # a message beyond MESSAGE_LIMIT
    ("compressed", 1002),  # RSV1 set without an agreed extension
])
def test_a_frame_the_protocol_refuses_closes_the_client(served: tuple[Guard, object], frame: str,
                                                        code: int) -> None:
    from websockets.frames import Frame, Opcode

    from tools.logger.live_guard import MESSAGE_LIMIT

    guard, _ = served
    s, answer = _raw_client(guard.port)
    with s:
        rest = answer.partition(b"\r\n\r\n")[2]
        text = json.dumps({"op": "subscribe", "subscriptions": []}).encode()
        if frame == "unmasked":
            data = Frame(Opcode.TEXT, text).serialize(mask=False)
        elif frame == "too big":
            # its header alone says so: the relay does not wait for the body (sending it whole would
            # meet a reset once the relay closes with the rest unread)
            data = bytes([0x82, 0x80 | 127]) + struct.pack("!Q", MESSAGE_LIMIT + 1) + b"mask\x01"
        else:
            data = Frame(Opcode.TEXT, text).serialize(mask=True)
            data = bytes([data[0] | 0x40]) + data[1:]  # RSV1, as a deflated frame has it
        s.sendall(data)
        assert _close_code(s, rest) == code
    assert guard.dropped == 1
