"""``navhil decode --device NAME FILE``: a raw byte dump (or ``-`` for stdin, or a live ``--port``) to
one JSON object per frame on stdout, and the decoder's statistics as one JSON object on stderr at the
end. Frames read from a port carry ``t``, the gateway time (s) their first byte arrived."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from typing import BinaryIO

from drivers import ports, registry
from drivers.frames import frame_to_dict
from tools.cli.arguments import number_arg
from tools.errors import UserError

CHUNK = 1 << 16


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("decode", help="decode one device's bytes (dump, stdin or port) to JSON lines")
    p.add_argument("--device", required=True, help=f"one of: {', '.join(registry.DEVICES)}")
    p.add_argument("--baud", type=number_arg(int), default=None, help="line rate (default: the device's)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("file", nargs="?", help="raw byte dump, or - for stdin")
    src.add_argument("--port", help="read live from a serial port or pyserial URL")
    p.add_argument("--duration", type=number_arg(), default=None, help="with --port: stop after this many s")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    dev = registry.get(args.device)
    decoder = dev.decoder(args.baud)
    chunks = _port_chunks(args.port, args.baud or dev.baud, args.duration) if args.port else \
        _file_chunks(args.file)
    out = sys.stdout

    def emit(frames: list) -> None:
        for frame in frames:
            out.write(json.dumps(frame_to_dict(frame)) + "\n")

    try:
        for data, t in chunks:
            emit(decoder.feed(data, t))
    except KeyboardInterrupt:
        pass
    emit(decoder.finish())
    out.flush()
    print(json.dumps(decoder.stats.as_dict()), file=sys.stderr)
    return 0


def _file_chunks(path: str) -> Iterator[tuple[bytes, None]]:
    src = _open(path)
    try:
        while chunk := src.read(CHUNK):
            yield chunk, None
    finally:
        if src is not sys.stdin.buffer:
            src.close()


def _open(path: str) -> BinaryIO:
    if path == "-":
        return sys.stdin.buffer
    try:
        return open(path, "rb")
    except OSError as e:
        raise UserError(f"cannot read {path}: {e.strerror}") from None


def _port_chunks(url: str, baud: int, duration: float | None) -> Iterator[tuple[bytes, float]]:
    port = ports.open_serial(url, baud)
    reader = ports.TimedReader(port, baud)
    try:
        yield from reader.chunks(None if duration is None else reader.clock() + duration)
    finally:
        port.close()
