"""SAE J1939 frames to and from navhil frames, through cantools and ``navhil.dbc``.

cantools does the signal layout and scaling; ids are packed with ``cantools.j1939`` (once per group, priority
and source) and unpacked here by bit operations (``unpack_id``, ``pgn_of``: cantools' own results, which
its function gives at a cost that shows at a bus's thousands of messages a second). The
DBC is loaded with a PGN mask, so a message from any source address finds its definition (the ids in
the DBC carry the gateway's own address). Values outside a signal's J1939 valid range (the DBC range)
are the standard error / not-available indicators: they decode to ``None`` (NaN in a vector) and
``None`` or NaN encodes as not available (all ones).

A frame's ``device`` is ``j1939:0xSA``, the node it came from; encoding sends from that address unless
told otherwise (frames of other devices are sent from the gateway's address).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.j1939 import Error as J1939Error
from cantools.j1939 import FrameId, frame_id_pack, pgn_unpack

from drivers.frames import Frame, GpsFrame, ImuFrame, MessageFrame
from drivers.j1939.pgns import BY_NAME, GATEWAY_ADDRESS, IMU_KIND, IMU_PARTS, PGNS, Pgn
from drivers.stream import DecoderStats

DBC_PATH = Path(__file__).with_name("navhil.dbc")
PGN_MASK = 0x03FFFF00  # data page, PDU format and PDU specific: the PGN of a PDU2 id without its address


def _load() -> cantools.database.can.Database:
    db = cantools.database.load_file(DBC_PATH, frame_id_mask=PGN_MASK)
    assert isinstance(db, cantools.database.can.Database), "a DBC file loads as a CAN database"
    return db


DB = _load()
DEVICE = "j1939"


def device_name(address: int) -> str:
    return f"{DEVICE}:{address:#04x}"


def address_of(device: str) -> int | None:
    """The source address in a ``j1939:0xSA`` device name, or None for another device."""
    prefix, sep, sa = device.partition(":")
    return int(sa, 16) if prefix == DEVICE and sep else None


@dataclass(frozen=True)
class _Row:
    """One signal as the codec uses it: the DBC signal, where it goes and its unit."""

    name: str
    key: str
    index: int | None
    is_attr: bool
    unit: float
    shift: int
    minimum: float
    maximum: float
    not_available: float  # the physical value of the all-ones raw value


def _plan(p: Pgn) -> tuple[Any, list[_Row], str | None]:
    msg = DB.get_message_by_name(p.name)
    names = {f.name for f in fields(p.frame)}
    mapping = "fields" if "fields" in names else ("extra" if "extra" in names else None)
    rows = []
    for spn in p.spns:
        sig = msg.get_signal_by_name(spn.signal)
        # every signal of navhil.dbc has its J1939 valid range and no value table
        assert sig.minimum is not None and sig.maximum is not None, f"{sig.name} has no range in the DBC"
        not_available = sig.conversion.raw_to_scaled((1 << sig.length) - 1)
        assert isinstance(not_available, int | float), f"{sig.name} has a value table in the DBC"
        key, _, rest = spn.target.partition("[")
        rows.append(_Row(sig.name, key, int(rest[:-1]) if rest else None, key in names, spn.unit, spn.shift,
                         sig.minimum, sig.maximum, not_available))
    return msg, rows, mapping


_PLANS = {p.name: _plan(p) for p in PGNS}


# -- encoding -----------------------------------------------------------------------------------------
def encode(frame: Frame, source: int | None = None) -> can.Message:
    """The CAN message for a frame of one parameter group (``kind`` VP1, VDS, SSI2, CCVS1, ...).
    An ImuFrame takes two messages: see ``imu_messages``."""
    if frame.kind not in BY_NAME or frame.kind in IMU_PARTS:
        raise ValueError(f"j1939 has no single message for {type(frame).__name__} {frame.kind!r}"
                         + (" (use imu_messages)" if isinstance(frame, ImuFrame) else ""))
    return _message(BY_NAME[frame.kind], frame, _source(frame, source))


def imu_messages(frame: ImuFrame, source: int | None = None) -> list[can.Message]:
    """ARI and ACCS for one IMU sample (axes: ``drivers.j1939.pgns``). Figures of merit come from
    ``status`` of a frame that came from J1939; any other device's sample is sent as functional."""
    sa = _source(frame, source)
    if address_of(frame.device) is None and frame.status:
        frame = ImuFrame(frame.device, frame.kind, frame.t, frame.accel, frame.gyro)
    return [_message(BY_NAME[name], frame, sa) for name in IMU_PARTS]


def solution_messages(lat: float | None, lon: float | None, heading: float | None, speed: float | None,
                      altitude: float | None, pitch: float | None, t: float | None = None,
                      source: int = GATEWAY_ADDRESS) -> list[can.Message]:
    """VP1 and VDS for a navigation solution: WGS-84 latitude and longitude (rad), heading (rad,
    clockwise from north, any turn), speed (m/s; J1939's is unsigned, so reversing sends 0), altitude
    (m) and pitch (rad, nose up). ``None`` sends not available."""
    if heading is not None and math.isfinite(heading):
        heading %= 2.0 * math.pi
    vp1 = GpsFrame(DEVICE, "VP1", t, lat=lat, lon=lon)
    vds = MessageFrame(DEVICE, "VDS", t, {"heading": heading, "speed": speed, "pitch": pitch,
                                          "altitude": altitude})
    return [encode(vp1, source), encode(vds, source)]


_IDS: dict[tuple[int, int, int], int] = {}  # (PGN, priority, source) -> id: packing one costs ~0.1 ms


def frame_id(p: Pgn, source: int) -> int:
    key = (p.pgn, p.priority, source)
    fid = _IDS.get(key)
    if fid is None:
        reserved, data_page, pdu_format, pdu_specific = pgn_unpack(p.pgn)
        fid = _IDS[key] = frame_id_pack(p.priority, reserved, data_page, pdu_format, pdu_specific, source)
    return fid


def unpack_id(fid: int) -> FrameId:
    """A 29-bit id's priority, reserved bit, data page, PDU format, PDU specific and source address, as
    ``cantools.j1939.frame_id_unpack`` gives them (its error for an id beyond 29 bits too)."""
    if not 0 <= fid <= 0x1FFFFFFF:
        raise J1939Error(f"Expected a frame id 0..0x1fffffff, but got {hex(fid)}.")
    return FrameId(fid >> 26, (fid >> 25) & 1, (fid >> 24) & 1, (fid >> 16) & 0xFF, (fid >> 8) & 0xFF,
                   fid & 0xFF)


def source_of(fid: int) -> int:
    """A 29-bit id's source address (the low byte; ``unpack_id``'s error beyond 29 bits)."""
    if not 0 <= fid <= 0x1FFFFFFF:
        unpack_id(fid)
    return fid & 0xFF


def pgn_of(fid: int) -> int:
    """A 29-bit id's PGN, as ``cantools.j1939.pgn_from_frame_id``: reserved and data page bits and the PDU
    format, and the PDU specific byte only for PDU2 (format 240 and above; in PDU1 it is the destination)."""
    if not 0 <= fid <= 0x1FFFFFFF:
        unpack_id(fid)
    pgn = (fid >> 8) & 0x3FFFF
    return pgn if (pgn >> 8) & 0xFF >= 240 else pgn & 0x3FF00


def _source(frame: Frame, source: int | None) -> int:
    if source is not None:
        return source
    sa = address_of(frame.device)
    return GATEWAY_ADDRESS if sa is None else sa


def _message(p: Pgn, frame: Frame, source: int) -> can.Message:
    msg, rows, mapping = _PLANS[p.name]
    values = {}
    for r in rows:
        if r.is_attr:
            v = getattr(frame, r.key)
            if r.index is not None:
                v = None if v is None else v[r.index]
        else:
            v = getattr(frame, mapping).get(r.key) if mapping else None
        if r.key == "status":
            values[r.name] = (v >> r.shift) & 3
        elif v is None or math.isnan(v):
            values[r.name] = r.not_available
        else:
            values[r.name] = min(max(v / r.unit, r.minimum), r.maximum)  # saturate, as a device does
    data = msg.encode(values, strict=False, padding=True)
    return can.Message(arbitration_id=frame_id(p, source), data=data, is_extended_id=True,
                       timestamp=frame.t if frame.t is not None else 0.0)


# -- decoding -----------------------------------------------------------------------------------------
class Decoder:
    """J1939 messages to frames, one ``can.Message`` at a time; counts what it cannot use in ``stats``
    (``unknown_messages``; counters ``bad_dlc``, ``standard_ids``, ``remote_frames``, ``error_frames``,
    ``unpaired``).

    An IMU on J1939 sends each sample as two messages, ARI (rates) and ACCS (accelerations). Fusion
    needs both in one ImuFrame, and these units send the pair back to back every cycle with nothing
    to tell samples apart but time. So the decoder holds the first of a pair per source address and
    emits one ImuFrame (stamped with the first's time) when the other part arrives within
    ``pair_window`` seconds; a part whose partner does not come (lost, or a unit that sends only one)
    is counted as ``unpaired`` and dropped, never joined with a neighbouring sample.
    """

    def __init__(self, pair_window: float = 0.005) -> None:
        self.pair_window = pair_window
        self.stats = DecoderStats()
        self._held: dict[int, tuple[str, float, dict[str, Any]]] = {}

    def feed_message(self, msg: can.Message) -> list[Frame]:
        """The frames completed by one received message (its ``timestamp`` becomes their ``t``)."""
        self.stats.bytes_in += len(msg.data)
        if msg.is_error_frame or msg.is_remote_frame:
            self.stats.count("error_frames" if msg.is_error_frame else "remote_frames")
            return []
        if not msg.is_extended_id:
            self.stats.count("standard_ids")
            return []
        try:
            dbm = DB.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            self.stats.unknown_messages += 1
            return []
        if msg.dlc != dbm.length or len(msg.data) != dbm.length:
            self.stats.count("bad_dlc")
            return []
        sa = source_of(msg.arbitration_id)
        values = dbm.decode(bytes(msg.data), decode_choices=False)
        assert isinstance(values, dict), "navhil.dbc has no container messages"
        frames = self._frames(BY_NAME[dbm.name], sa, msg.timestamp, values)
        self.stats.frames += len(frames)
        return frames

    def finish(self) -> list[Frame]:
        """End of input: a held half of an IMU sample will not be completed."""
        self.stats.count("unpaired", len(self._held))
        self._held.clear()
        return []

    def _frames(self, p: Pgn, sa: int, t: float, values: dict[str, Any]) -> list[Frame]:
        _, rows, mapping = _PLANS[p.name]
        attrs: dict[str, Any] = {}
        vectors: dict[str, list[float]] = {}
        named: dict[str, Any] = {}
        for r in rows:
            v = values[r.name]
            if r.key == "status":
                attrs["status"] = attrs.get("status", 0) | int(v) << r.shift
                continue
            v = v * r.unit if r.minimum <= v <= r.maximum else None
            if r.index is not None:
                vectors.setdefault(r.key, [math.nan] * 3)[r.index] = math.nan if v is None else v
            elif r.is_attr:
                attrs[r.key] = v
            else:
                named[r.key] = v
        attrs.update((k, tuple(vec)) for k, vec in vectors.items())
        if mapping:
            attrs[mapping] = named
        if p.name in IMU_PARTS:
            return self._pair(p.name, sa, t, attrs)
        return [p.frame(device=device_name(sa), kind=p.name, t=t, **attrs)]

    def _pair(self, part: str, sa: int, t: float, attrs: dict[str, Any]) -> list[Frame]:
        held = self._held.pop(sa, None)
        if held is not None:
            other, t0, attrs0 = held
            if other != part and abs(t - t0) <= self.pair_window:
                status = attrs0.pop("status") | attrs.pop("status")
                return [ImuFrame(device_name(sa), IMU_KIND, min(t0, t), status=status, **attrs0, **attrs)]
            self.stats.count("unpaired")
        self._held[sa] = (part, t, attrs)
        return []
