"""Message tables for binary protocols and the one codec that walks them.

A message is a list of ``Field`` rows in wire order: the vendor's name, the wire type code, the scale
to SI units, and where the value goes in the frame (``"accel[0]"`` for a vector component, ``"seq"`` for
a frame attribute; any other name lands in the frame's ``fields``/``extra`` mapping). The codec packs
the rows into one ``struct`` format, so decoding a packet is one ``unpack_from`` and a walk over rows.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

# Wire type codes (the 440 manual's names; Superstar II uses the same sizes).
_STRUCT = {"U1": "B", "I1": "b", "U2": "H", "I2": "h", "U4": "I", "I4": "i", "F4": "f", "F8": "d",
           "X2": "2s", "PAD1": "x"}
_RANGE = {"U1": (0, 0xFF), "I1": (-0x80, 0x7F), "U2": (0, 0xFFFF), "I2": (-0x8000, 0x7FFF),
          "U4": (0, 0xFFFFFFFF), "I4": (-0x80000000, 0x7FFFFFFF)}


@dataclass(frozen=True)
class Field:
    """One wire field. ``value = raw * scale + offset``; ``target`` is where it goes in the frame."""

    name: str
    wire: str
    scale: float = 1.0
    target: str | None = None
    offset: float = 0.0


@dataclass(frozen=True)
class Message:
    """A message: its kind (device's name), the frame class it decodes to and its fields.

    ``decode_extra``/``encode_extra`` handle a variable-length tail after the fixed fields (a string,
    a repeated block); they read and write the frame's ``fields`` mapping.
    """

    kind: str
    frame: type
    fields: Sequence[Field] = ()
    decode_extra: Callable[[bytes], dict[str, Any]] | None = None
    encode_extra: Callable[[Any], bytes] | None = None


class TableCodec:
    """Decode and encode the payloads of one device's messages, big- or little-endian."""

    def __init__(self, device: str, messages: Sequence[Message], big_endian: bool) -> None:
        self.device = device
        self.messages = {m.kind: m for m in messages}
        order = ">" if big_endian else "<"
        self._plans = {m.kind: _Plan(m, order) for m in messages}

    def layout(self, kind: str) -> struct.Struct:
        """The compiled struct of a message's fixed fields, one value per row in table order (for a
        decoder's hot path that builds its frames itself)."""
        return self._plans[kind].struct

    def decode(self, kind: str, payload: bytes | bytearray | memoryview, t: float | None) -> Any:
        """The frame for one payload. Raises ValueError (or struct.error) if it does not fit."""
        plan = self._plans[kind]
        raw = plan.struct.unpack_from(payload, 0)
        attrs: dict[str, Any] = {}
        vectors: dict[str, list[Any]] = {}
        mapping: dict[str, Any] = {}
        for r, (key, idx, scale, offset, is_attr) in zip(raw, plan.rows, strict=True):
            if key is None:
                continue
            v = r if (scale == 1.0 and not offset) else r * scale + offset
            if idx is not None:
                vectors.setdefault(key, [None, None, None])[idx] = v
            elif is_attr:
                attrs[key] = v
            else:
                mapping[key] = v
        for key, vec in vectors.items():
            attrs[key] = tuple(vec)
        msg = plan.message
        if msg.decode_extra is not None:
            mapping.update(msg.decode_extra(bytes(payload[plan.struct.size:])))
        if plan.mapping_attr is not None:
            attrs[plan.mapping_attr] = mapping
        return msg.frame(device=self.device, kind=kind, t=t, **attrs)

    def encode(self, frame: Any) -> bytes:
        """The payload bytes of a frame; values are rounded to the wire's resolution and clamped to
        the wire type's range (as a device saturates), never wrapped."""
        plan = self._plans[frame.kind]
        mapping = getattr(frame, plan.mapping_attr) if plan.mapping_attr else {}
        vals = []
        for (key, idx, scale, offset, is_attr), wire in zip(plan.rows, plan.wires, strict=True):
            if key is None:
                vals.append(b"\0\0" if wire == "X2" else 0)
                continue
            v = getattr(frame, key) if is_attr else mapping.get(key, 0)
            if idx is not None:
                v = v[idx]
            vals.append(_to_raw(v, wire, scale, offset))
        data = plan.struct.pack(*vals)
        msg = plan.message
        if msg.encode_extra is not None:
            data += msg.encode_extra(mapping)
        return data


def _to_raw(v: Any, wire: str, scale: float, offset: float) -> Any:
    if wire in ("F4", "F8"):
        return float(v)
    if wire == "X2":
        return bytes(v)
    x = (v - offset) / scale if (scale != 1.0 or offset) else v
    if isinstance(x, float):
        if math.isnan(x):
            raise ValueError("cannot encode NaN in an integer field")
        x = round(x)
    lo, hi = _RANGE[wire]
    return min(max(int(x), lo), hi)


class _Plan:
    def __init__(self, msg: Message, order: str) -> None:
        self.message = msg
        names = {f.name for f in dataclasses.fields(msg.frame)}
        self.mapping_attr = "fields" if "fields" in names else ("extra" if "extra" in names else None)
        fmt = order
        rows = []
        wires = []
        for f in msg.fields:
            fmt += _STRUCT[f.wire]
            if f.wire == "PAD1":
                continue
            key, idx = f.target, None
            if key is not None and key.endswith("]"):
                key, _, rest = key.partition("[")
                idx = int(rest[:-1])
            is_attr = key in names
            if key is not None and not is_attr and self.mapping_attr is None:
                raise ValueError(f"{msg.kind}: {key} is not a field of {msg.frame.__name__}")
            rows.append((key, idx, f.scale, f.offset, is_attr))
            wires.append(f.wire)
        self.struct = struct.Struct(fmt)
        self.rows = rows
        self.wires = wires
