"""A capture completed after its writer was killed (SIGKILL, power loss, full disk), or one with damaged
chunks: every message of every chunk that verifies, rewritten into a complete file.

The input is only read: the walk (``mcap_scan.walk``) goes from its start past damage to every later
chunk, and the output is written to a temporary file of its own and renamed at the end.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tools import __version__
from tools.capture import CaptureError
from tools.capture.atomic import check_output, replacing
from tools.capture.mcap_scan import MAGIC, McapFile, Message, Metadata, Schema, walk
from tools.capture.reader import damage_entry, navhil_metadata
from tools.capture.writer import ChunkedWriter

BATCH = 8192  # messages handed to the record builder at once


class NothingRecovered(CaptureError):
    """A recovery that found no message it could verify."""


@dataclass
class Recovery:
    """What ``recover`` kept (messages per topic) and lost (damage entries as ``Capture.damage`` gives
    them, messages whose channel was lost, bytes at the end cut short)."""

    kept: dict[str, int]
    lost: list[dict[str, Any]]
    orphaned: int
    tail: int
    complete_input: bool


def recover(src: str | Path, dst: str | Path) -> Recovery:
    """Rewrite a capture (an interrupted ``.part``, or a complete file with damage) as a complete one
    with every message of every chunk that verifies: damaged chunks and bytes that are no record are
    skipped, and the walk goes on to the end. The input is only read; the output is written to a
    temporary file of its own and renamed at the end. NothingRecovered when no message verifies (no
    output is written)."""
    src, dst = Path(src), Path(dst)
    check_output(dst, [src], "recovered capture")
    try:
        mf = McapFile(src)
    except OSError as e:
        raise CaptureError(f"cannot read {src}: {e.strerror}") from None
    try:
        if not mf.buf:  # a writer killed before its header reached the disk
            raise NothingRecovered(f"{src} is empty: nothing recovered")
        if mf.buf[:len(MAGIC)] != MAGIC:
            raise CaptureError(f"{src} is not an MCAP file: nothing to recover")
        kept: dict[str, int] = {}
        orphaned = 0
        try:
            with replacing(dst, [src]) as tmp, open(tmp, "wb") as f:
                out = ChunkedWriter(f, f"navhil/{__version__} recover")
                schemas: dict[int, int] = {}
                channels: dict[int, tuple[int, str]] = {}
                names: set[str] = set()  # the metadata records written

                run: list[tuple[int, int, int, bytes, int]] = []  # messages not yet handed over

                def drain() -> None:  # the messages so far, before any other record: as one by one
                    if run:
                        out.messages(run)
                        run.clear()

                def keep(records: list[Any]) -> None:
                    nonlocal orphaned
                    for r in records:
                        if type(r) is Message:
                            ch = channels.get(r.channel_id)
                            if ch is None:
                                orphaned += 1
                                continue
                            run.append((ch[0], r.log_time, r.publish_time, r.data, r.sequence))
                            kept[ch[1]] = kept.get(ch[1], 0) + 1
                            continue
                        drain()
                        if type(r) is Schema:
                            if r.id not in schemas:
                                schemas[r.id] = out.schema(r.name, r.encoding, r.data)
                        elif type(r) is Metadata:
                            if r.name != "navhil" or navhil_metadata(r.metadata) is not None:
                                out.metadata(r.name, r.metadata)
                                names.add(r.name)
                        elif r.id not in channels:
                            channels[r.id] = (out.channel(r.topic, r.message_encoding,
                                                          schemas.get(r.schema_id, 0), r.metadata), r.topic)
                    if len(run) >= BATCH:
                        drain()

                w = walk(mf.buf, keep)
                drain()
                if not kept:
                    raise NothingRecovered(f"{src}: no message could be verified: nothing recovered")
                meta = next((navhil_metadata(m.metadata) for m in w.metadata if m.name == "navhil"), None)
                if "navhil" not in names or meta is None:  # damaged or lost: the times stay POSIX
                    meta = {"source": f"recover {src.name}: the navhil metadata was lost", "origin_ns": 0}
                    out.metadata("navhil", {k: json.dumps(v) for k, v in meta.items()})
                origin_ns = meta.get("origin_ns", 0)  # a record without the key: t = 0 at POSIX 0
                lost = [damage_entry(d, w.channels, origin_ns) for d in w.damage]
                out.metadata("navhil.recover", {"source": json.dumps(src.name), "lost": json.dumps(lost),
                                                "orphaned": json.dumps(orphaned), "tail": json.dumps(w.tail)})
                out.finish()
        except OSError as e:
            raise CaptureError(f"cannot recover {src} into {dst}: {e.strerror}") from None
    finally:
        mf.close()
    return Recovery(kept, lost, orphaned, w.tail, w.ended)


class _Found(Exception):
    """A message verified: the walk can stop."""


def holds_no_message(path: Path) -> bool:
    """Whether ``path`` is empty or an MCAP (maybe cut short) in which no message verifies and nothing is
    damaged: nothing ``navhil recover`` could save. A file that does not start as an MCAP is not ours to
    judge. The same walk as ``recover``'s, stopped at the first message."""
    def stop_at_a_message(records: list[Any]) -> None:
        if any(type(r) is Message for r in records):
            raise _Found

    mf = McapFile(path)
    try:
        head = bytes(mf.buf[:len(MAGIC)])
        if not MAGIC.startswith(head):
            return False
        if len(head) < len(MAGIC):
            return True  # empty, or cut inside the magic
        try:
            w = walk(mf.buf, stop_at_a_message)
        except _Found:
            return False
        return not w.damage
    finally:
        mf.close()
