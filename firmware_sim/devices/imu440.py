"""IMU-440CA-200 firmware: the 440 series' host commands and its continuous S1/S2 output
(docs/devices.md#imu-440).

Commands answered (docs/devices.md#imu-440-commands-and-fields): ``PK`` (framed, and the bare ``UUPK``) ->
framed ``PK`` [ASSUMPTION, docs/devices.md#imu-440-framing-and-crc: the reply is the framed packet]; ``CH`` ->
echo; ``GP`` -> the requested S1, S2, ID, VR or T0, ``NAK`` for any other type; ``SR`` -> ``SR``, then the
unit restarts with its EEPROM settings and its counter at 0; ``SF``/``WF`` -> the IDs set (RAM now / EEPROM at
the next restart), plus a ``NAK`` when any field or value was refused (the manual: both may come from one
command); ``GF``/``RF`` -> (ID, value) pairs from RAM / EEPROM, ``NAK`` for an unknown field; ``AR``, ``WC``
and anything else (VG/AHRS/NAV commands, unknown types) -> ``NAK`` with the failed type.

Fields (docs/devices.md#imu-440-commands-and-fields, python-openimu's IDs): 1 rate divider (0 quiet, 1, 2, 4,
5, 10, 20, 25, 50: 100 Hz / divider), 2 baud code (``BAUD_CODES``), 3 continuous packet type (S1 or S2: the
IMU variant has no attitude packets), 5/6 low-pass settings (kept and reported; the simulated samples already
carry the sensor's own bandwidth, so they do not filter again), 7 orientation (only 0: the samples are in the
unit's default axes). A baud change takes effect after the reply, which goes out at the old baud [ASSUMPTION].
The EEPROM holds the rig's configuration (S1, 100 Hz, 115200); the factory's (38400 baud, 25 Hz) is itself an
assumption in docs/devices.md#defaults.

T0 is 28 zero bytes and BITstatus 0 ("all passed") [ASSUMPTION, docs/devices.md#imu-440-payloads-and-scales].
S2 integrates over the packet period (continuous) or since the previous poll (polled), by the rectangle rule
over the samples.
"""

from __future__ import annotations

import numpy as np

from drivers.frames import Frame, ImuDeltaFrame, MessageFrame
from drivers.imu440 import Decoder, encode, packet
from drivers.imu440.codec import CODEC
from drivers.imu440.messages import (
    BASE_RATE,
    BAUD_CODES,
    FIELD_ACCEL_LPF,
    FIELD_BAUD,
    FIELD_ORIENTATION,
    FIELD_PACKET_TYPE,
    FIELD_RATE_DIVIDER,
    FIELD_RATE_LPF,
    RATE_DIVIDERS,
)
from firmware_sim.devices.base import Schedule, SimDevice
from firmware_sim.errors import ImuSamples

CONTINUOUS = ("S1", "S2")
POLLED = ("S1", "S2", "ID", "VR", "T0")
CODE_OF_BAUD = {b: c for c, b in BAUD_CODES.items()}
RIG_SETTINGS = {FIELD_RATE_DIVIDER: 1, FIELD_BAUD: CODE_OF_BAUD[115200],
                FIELD_PACKET_TYPE: int.from_bytes(b"S1", "big"), FIELD_ACCEL_LPF: 0, FIELD_RATE_LPF: 0,
                FIELD_ORIENTATION: 0}
SERIAL = 1043002
MODEL = "IMU440CA-200 navhil-sim"  # "version string, space, firmware part number" (NAV440-UM Table 34)
VERSION = {"major": 1, "minor": 0, "patch": 0, "stage": 0, "build": 0}
_S1 = CODEC.messages["S1"]
_S1_LAYOUT = CODEC.layout("S1")
_INT_WIRE = {"I2": np.int16, "U2": np.uint16, "I4": np.int32, "U4": np.uint32}


def _s1_rows(s: ImuSamples) -> tuple[list[list[int]], int]:
    """Every sample's S1 fields as raw wire integers, in the table's order, and the index of the counter
    (filled in when the packet is sent). The table's scales, the codec's rounding (half to even) and its
    clamping to the wire type, done for all samples at once: ``drivers.imu440.encode`` of the same
    ``ImuFrame`` gives the same bytes (tests/test_devices.py), at a fraction of the time."""
    values = {"temperature": s.temperature, "status": np.zeros(len(s.t)), "seq": np.zeros(len(s.t))}
    for i in range(3):
        values[f"accel[{i}]"] = s.accel[:, i]
        values[f"gyro[{i}]"] = s.gyro[:, i]
        values[f"rate_temperature[{i}]"] = s.rate_temperature[:, i]
    cols = []
    for f in _S1.fields:
        info = np.iinfo(_INT_WIRE[f.wire])
        cols.append(np.clip(np.rint((values[f.target] - f.offset) / f.scale), info.min, info.max))
    seq = [f.target for f in _S1.fields].index("seq")
    return np.stack(cols, axis=1).astype(np.int64).tolist(), seq


def _valid(field: int, value: int) -> bool:
    if field == FIELD_RATE_DIVIDER:
        return value in RATE_DIVIDERS
    if field == FIELD_BAUD:
        return value in BAUD_CODES
    if field == FIELD_PACKET_TYPE:
        return value.to_bytes(2, "big").decode("latin-1") in CONTINUOUS
    if field == FIELD_ORIENTATION:
        return value == 0
    return field in (FIELD_ACCEL_LPF, FIELD_RATE_LPF)


def _nak(kind: bytes | str) -> bytes:
    name = kind.decode("latin-1") if isinstance(kind, bytes) else kind
    return encode(MessageFrame("imu440", "NAK", None, {"type": name}))


class _HostSide(Decoder):
    """The unit's receiver: the drivers' decoder (bare ``UUPK`` accepted), which also says which type a
    well-framed packet of an unknown type had, so the firmware can NAK it."""

    def _read(self, buf: bytearray, i: int, t: float | None) -> tuple[int, Frame | None]:
        unknown = self.stats.unknown_messages
        n, frame = super()._read(buf, i, t)
        if n > 0 and frame is None and self.stats.unknown_messages > unknown:
            return n, MessageFrame("imu440", "unknown", t, {"type": bytes(buf[i + 2:i + 4])})
        return n, frame


class Imu440(SimDevice):
    """An IMU-440 streaming ``samples`` (sensor axes, at ``BASE_RATE`` or any rate: the divider counts
    samples). ``eeprom`` overrides the power-up settings (field ID -> value)."""

    name = "imu440"

    def __init__(self, samples: ImuSamples, eeprom: dict[int, int] | None = None) -> None:
        self.eeprom = {**RIG_SETTINGS, **(eeprom or {})}
        super().__init__(BAUD_CODES[self.eeprom[FIELD_BAUD]], _HostSide(bare_ping=True))
        self.samples = samples
        t = samples.t
        dt = np.diff(t, prepend=t[0] - (t[1] - t[0] if len(t) > 1 else 1.0 / BASE_RATE))
        # Running integrals (rectangle rule) for S2: the increment between two samples is a difference.
        self._dvel = np.cumsum(samples.accel * dt[:, None], axis=0)
        self._dtheta = np.cumsum(samples.gyro * dt[:, None], axis=0)
        self._s1_rows, self._s1_seq = _s1_rows(samples)
        self._restart()

    def _restart(self) -> None:
        self.ram = dict(self.eeprom)
        self.baud = BAUD_CODES[self.ram[FIELD_BAUD]]
        self.counter = 0
        self._last_continuous: int | None = None
        self._last_poll: int | None = None

    @property
    def divider(self) -> int:
        return self.ram[FIELD_RATE_DIVIDER]

    @property
    def packet_type(self) -> str:
        return self.ram[FIELD_PACKET_TYPE].to_bytes(2, "big").decode("latin-1")

    @property
    def settings(self) -> dict[str, object]:
        rate = BASE_RATE / self.divider if self.divider else 0.0
        return {"packet": self.packet_type, "rate_hz": rate, "divider": self.divider, "baud": self.baud,
                "mode": "continuous" if self.divider else "polled",
                "fields": {str(k): v for k, v in sorted(self.ram.items())}}

    # -- output -----------------------------------------------------------------------------------------
    def _due(self, t0: float, t1: float) -> Schedule:
        d = self.divider
        if d == 0:
            return []
        t = self.samples.t
        i0, i1 = np.searchsorted(t, [t0, t1])
        first = i0 + (-i0) % d
        out = []
        for k in range(first, i1, d):
            since = k - d if self._last_continuous is None else self._last_continuous
            out.append((float(t[k]), self._packet(self.packet_type, k, since)))
            self._last_continuous = k
        return out

    def _packet(self, kind: str, k: int, since: int) -> bytes:
        """The S1 or S2 packet of sample ``k`` (S2: the increments after sample ``since``)."""
        seq = self.counter
        self.counter = (self.counter + 1) & 0xFFFF
        if kind == "S1":
            row = self._s1_rows[k]
            row[self._s1_seq] = seq
            return packet("S1", _S1_LAYOUT.pack(*row))
        dvel = self._dvel[k] - (self._dvel[since] if since >= 0 else 0.0)
        dtheta = self._dtheta[k] - (self._dtheta[since] if since >= 0 else 0.0)
        return encode(ImuDeltaFrame("imu440", "S2", None, tuple(dvel), tuple(dtheta), 0, seq))

    # -- commands ---------------------------------------------------------------------------------------
    def _quiet(self, t: float) -> list[Frame]:
        return self._rx.idle(t)

    def _command(self, frame: Frame, t: float) -> bytes:
        kind = frame.kind
        f = frame.fields if isinstance(frame, MessageFrame) else {}
        if kind == "PK":
            return packet("PK")
        if kind == "CH":
            return packet("CH", bytes(f.get("data", b"")))
        if kind == "GP":
            return self._poll(f["type"], t)
        if kind == "SR":
            reply = packet("SR")
            self._restart()
            return reply
        if kind in ("SF", "WF") and "settings" in f:
            return self._set(kind, f["settings"])
        if kind in ("GF", "RF") and "ids" in f:
            return self._get(kind, f["ids"])
        return _nak(f.get("type", kind) if kind == "unknown" else kind)

    def _poll(self, kind: str, t: float) -> bytes:
        if kind not in POLLED:
            return _nak("GP")
        if kind == "ID":
            return encode(MessageFrame("imu440", "ID", None, {"serial": SERIAL, "model": MODEL}))
        if kind == "VR":
            return encode(MessageFrame("imu440", "VR", None, VERSION))
        if kind == "T0":
            return encode(MessageFrame("imu440", "T0", None, {"data": bytes(28)}))
        k = int(np.searchsorted(self.samples.t, t, side="right")) - 1
        if k < 0:
            return _nak("GP")  # no sample yet
        since = k - 1 if self._last_poll is None else self._last_poll
        self._last_poll = k
        return self._packet(kind, k, since)

    def _set(self, kind: str, pairs: tuple[tuple[int, int], ...]) -> bytes:
        store = self.ram if kind == "SF" else self.eeprom
        ok = [(fid, v) for fid, v in pairs if _valid(fid, v)]
        ids = tuple(fid for fid, _ in ok)
        reply = encode(MessageFrame("imu440", kind, None, {"ids": ids})) if ok else b""
        store.update(ok)
        if len(ok) < len(pairs):
            reply += _nak(kind)
        if kind == "SF":
            self.baud = BAUD_CODES[self.ram[FIELD_BAUD]]
            self._last_continuous = None
        return reply

    def _get(self, kind: str, ids: tuple[int, ...]) -> bytes:
        store = self.ram if kind == "GF" else self.eeprom
        if not ids or any(fid not in store for fid in ids):
            return _nak(kind)
        pairs = tuple((fid, store[fid]) for fid in ids)
        return encode(MessageFrame("imu440", kind, None, {"settings": pairs}))
