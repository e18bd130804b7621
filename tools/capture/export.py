"""One channel of a capture as a table for spreadsheets and pandas (``navhil export --csv``): a column
``t`` (s, capture clock), then one column per field, nested fields dotted (``accel.x``), repeated ones
numbered (``position_covariance.0``), key/value lists by key (``metadata.mode``); enums by name; an
absent optional field is an empty cell. A raw channel gives ``t`` and the bytes of each read in hex."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from google.protobuf.message import Message

from tools.capture.reader import Capture
from tools.errors import UserError

TIMESTAMP = "google.protobuf.Timestamp"


def flatten(msg: Any, prefix: str = "") -> dict[str, Any]:
    """A protobuf message or JSON value as {column: scalar} (names as the module docstring says)."""
    out: dict[str, Any] = {}
    if isinstance(msg, Message):
        _proto(msg, prefix, out)
    else:
        _json(msg, prefix, out)
    return out


def _proto(msg: Message, prefix: str, out: dict[str, Any]) -> None:
    for fd in msg.DESCRIPTOR.fields:
        name = prefix + fd.name
        value = getattr(msg, fd.name)
        if fd.is_repeated:
            kind = fd.message_type
            if kind is not None and {"key", "value"} <= set(kind.fields_by_name):
                for kv in value:
                    out[f"{name}.{kv.key}"] = kv.value
            else:
                for i, v in enumerate(value):
                    if kind is not None:
                        _proto(v, f"{name}.{i}.", out)
                    else:
                        out[f"{name}.{i}"] = v
        elif fd.has_presence and not msg.HasField(fd.name):
            continue
        elif fd.message_type is not None and fd.message_type.full_name == TIMESTAMP:
            out[name] = value.seconds + value.nanos / 1e9  # POSIX s
        elif fd.message_type is not None:
            _proto(value, name + ".", out)
        elif fd.enum_type is not None:
            out[name] = fd.enum_type.values_by_number[value].name if value in fd.enum_type.values_by_number \
                else value
        else:
            out[name] = value


def _json(value: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _json(v, f"{prefix}{k}.", out)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _json(v, f"{prefix}{i}.", out)
    else:
        out[prefix.rstrip(".")] = "" if value is None else value


def rows(path: str | Path, topic: str) -> Iterator[dict[str, Any]]:
    """The rows of ``topic``: {"t": s, column: value, ...}."""
    with Capture(path) as c:
        topics = c.topics()
        if topic not in topics:
            raise UserError(f"{path} has no topic {topic} (it has: {', '.join(sorted(topics))})")
        if topic.endswith("/raw") and not topics[topic][0]:
            for t, data in c.raw(topic.split("/")[1]):
                yield {"t": t, "hex": data.hex()}
            return
        for t, msg in c.decoded(topic):
            yield {"t": t, **flatten(msg)}


def export_csv(path: str | Path, topic: str, out: IO[str]) -> int:
    """Write ``topic`` as CSV to ``out``; returns the number of rows. Two passes: the first finds every
    column (fields absent from the first messages still get one)."""
    columns: dict[str, None] = {"t": None}
    for row in rows(path, topic):
        columns.update(dict.fromkeys(row))
    writer = csv.DictWriter(out, fieldnames=list(columns), restval="", lineterminator="\n")
    writer.writeheader()
    n = 0
    for row in rows(path, topic):
        writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})
        n += 1
    return n
