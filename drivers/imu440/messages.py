"""The 440 series' packet table (NAV440 User Manual, Table 13 and the payload tables;
docs/devices.md#imu-440-packet-table).

Names follow the manual. Scales turn raw counts into SI units: accelerations in m/s^2 (the manual's
20/2^16 g with g = 9.80665), rates in rad/s, temperatures in deg C, magnetic field in gauss, angles in
rad, times of week in s.
"""

from __future__ import annotations

import math
import struct
from typing import Any

from drivers.binary import Field, Message
from drivers.frames import AttitudeFrame, ImuDeltaFrame, ImuFrame, MessageFrame

G = 9.80665
ACCEL = 20.0 / 2**16 * G
RATE = 7.0 * math.pi / 2**16
TEMP = 200.0 / 2**16
MAG = 2.0 / 2**16
ANGLE = 2.0 * math.pi / 2**16
VEL = 512.0 / 2**16
LATLON = 2.0 * math.pi / 2**32
ALT = 0.25  # "shifted two's complement" in the manual; offset not known, so plain I2 x 0.25 m (assumed)
DVEL = 200.0 / 2**32
DANGLE = 7.0 * math.pi / 2**32
MS = 1e-3


def _deltas(name: str, scale: float, target: str) -> list[Field]:
    return [Field(f"{a}{name}", "I4", scale, f"{target}[{i}]") for i, a in enumerate("xyz")]


def _accel() -> list[Field]:
    return [Field(f"{a}Accel", "I2", ACCEL, f"accel[{i}]") for i, a in enumerate("xyz")]


def _rates(corrected: bool = False) -> list[Field]:
    sfx = "RateCorrected" if corrected else "Rate"
    return [Field(f"{a}{sfx}", "I2", RATE, f"gyro[{i}]") for i, a in enumerate("xyz")]


def _mags() -> list[Field]:
    return [Field(f"{a}Mag", "I2", MAG, f"mag[{i}]") for i, a in enumerate("xyz")]


def _rate_temps() -> list[Field]:
    return [Field(f"{a}RateTemp", "I2", TEMP, f"rate_temperature[{i}]") for i, a in enumerate("xyz")]


def _angles(yaw: str) -> list[Field]:
    return [Field("rollAngle", "I2", ANGLE, "roll"), Field("pitchAngle", "I2", ANGLE, "pitch"),
            Field(yaw, "I2", ANGLE, "yaw")]


_BIT = Field("BITstatus", "U2", 1, "status")
_COUNTER = Field("counter", "U2", 1, "seq")
_ITOW16 = Field("GPSITOW", "U2", MS, "t_dev")
_ITOW32 = Field("timeITOW", "U4", MS, "t_dev")
_NED = [Field(f"{a}Vel", "I2", VEL, f"vel_ned[{i}]") for i, a in enumerate("ned")]
_LONLAT = [Field("longitudeGPS", "I4", LATLON, "lon"), Field("latitudeGPS", "I4", LATLON, "lat")]
_ALT = Field("altitudeGPS", "I2", ALT, "alt")


# -- variable-length payloads -------------------------------------------------------------------------
def _dec_id(tail: bytes) -> dict[str, Any]:
    text = tail[:-1] if tail.endswith(b"\0") else tail
    return {"model": text.decode("latin-1")}


def _enc_id(f: Any) -> bytes:
    return f["model"].encode("latin-1") + b"\0"


def _dec_data(tail: bytes) -> dict[str, Any]:
    return {"data": tail}


def _enc_data(f: Any) -> bytes:
    return bytes(f.get("data", b""))


def _dec_type(tail: bytes) -> dict[str, Any]:
    return {"type": tail.decode("latin-1")}


def _enc_type(f: Any) -> bytes:
    return f["type"].encode("latin-1")


def _dec_field_list(tail: bytes) -> dict[str, Any]:
    """numFields, then either field IDs (2 bytes each) or (ID, value) pairs (4 bytes each)."""
    n = tail[0]
    body = tail[1:]
    if len(body) == 4 * n and n:
        pairs = struct.unpack(f">{2 * n}H", body)
        return {"settings": tuple(zip(pairs[::2], pairs[1::2], strict=True))}
    if len(body) == 2 * n:
        return {"ids": struct.unpack(f">{n}H", body)}
    raise ValueError("field list length does not match its count")


def _enc_field_list(f: Any) -> bytes:
    if "settings" in f:
        pairs = f["settings"]
        return bytes([len(pairs)]) + b"".join(struct.pack(">HH", k, v) for k, v in pairs)
    ids = f.get("ids", ())
    return bytes([len(ids)]) + struct.pack(f">{len(ids)}H", *ids)


MESSAGES = [
    # Output (sensor) packets.
    Message("S0", ImuFrame, [*_accel(), *_rates(), *_mags(), *_rate_temps(),
                             Field("boardTemp", "I2", TEMP, "temperature"), _ITOW16, _BIT]),
    Message("S1", ImuFrame, [*_accel(), *_rates(), *_rate_temps(),
                             Field("boardTemp", "I2", TEMP, "temperature"), _COUNTER, _BIT]),
    Message("S2", ImuDeltaFrame, [*_deltas("DeltaVel", DVEL, "dvel"),
                                  *_deltas("DeltaAngle", DANGLE, "dtheta"), _COUNTER, _BIT]),
    Message("A0", AttitudeFrame, [*_angles("yawAngleMag"), *_rates(True), *_accel(), *_mags(),
                                  Field("xRateTemp", "I2", TEMP, "temperature"), _ITOW16, _BIT]),
    Message("A1", AttitudeFrame, [*_angles("yawAngleMag"), *_rates(True), *_accel(), *_mags(),
                                  Field("xRateTemp", "I2", TEMP, "temperature"), _ITOW32, _BIT]),
    Message("A2", AttitudeFrame, [*_angles("yawAngle"), *_rates(True), *_accel(), *_rate_temps(),
                                  _ITOW32, _BIT]),
    Message("N0", AttitudeFrame, [*_angles("yawAngleTrue"), *_rates(True), *_NED, *_LONLAT, _ALT,
                                  _ITOW16, _BIT]),
    Message("N1", AttitudeFrame, [*_angles("yawAngleTrue"), *_rates(True), *_accel(), *_NED, *_LONLAT,
                                  _ALT, Field("xRateTemp", "I2", TEMP, "temperature"), _ITOW32, _BIT]),
    # Polled replies.
    Message("ID", MessageFrame, [Field("serialNumber", "U4", 1, "serial")], _dec_id, _enc_id),
    Message("VR", MessageFrame, [Field("majorVersion", "U1", 1, "major"),
                                 Field("minorVersion", "U1", 1, "minor"),
                                 Field("patch", "U1", 1, "patch"), Field("stage", "U1", 1, "stage"),
                                 Field("buildNumber", "U1", 1, "build")]),
    Message("T0", MessageFrame, [], _dec_data, _enc_data),  # layout not retrieved: kept as bytes
    Message("NAK", MessageFrame, [], _dec_type, _enc_type),
    # Input commands (and their echoes from the unit).
    Message("PK", MessageFrame),
    Message("CH", MessageFrame, [], _dec_data, _enc_data),
    Message("GP", MessageFrame, [], _dec_type, _enc_type),
    Message("AR", MessageFrame),
    Message("SR", MessageFrame),
    Message("SF", MessageFrame, [], _dec_field_list, _enc_field_list),
    Message("WF", MessageFrame, [], _dec_field_list, _enc_field_list),
    Message("GF", MessageFrame, [], _dec_field_list, _enc_field_list),
    Message("RF", MessageFrame, [], _dec_field_list, _enc_field_list),
]

# Packet type bytes on the wire. NAK is 0x15 0x15, every other type is its two ASCII letters.
TYPE_BYTES = {m.kind: (b"\x15\x15" if m.kind == "NAK" else m.kind.encode()) for m in MESSAGES}
KIND_OF = {v: k for k, v in TYPE_BYTES.items()}

# Exact payload lengths of the fixed packets (Table 13); variable ones are checked by their decoder.
FIXED_LENGTH = {"S0": 30, "S1": 24, "S2": 28, "A0": 30, "A1": 32, "A2": 30, "N0": 32, "N1": 42,
                "VR": 5, "T0": 28, "NAK": 2, "GP": 2, "PK": 0, "AR": 0, "SR": 0}
MIN_LENGTH = {"ID": 5, "SF": 1, "WF": 1, "GF": 1, "RF": 1}

# Configuration field IDs (python-openimu's DMU profile; the manual's field table was not retrieved).
FIELD_RATE_DIVIDER = 0x0001
FIELD_BAUD = 0x0002
FIELD_PACKET_TYPE = 0x0003
FIELD_ACCEL_LPF = 0x0005
FIELD_RATE_LPF = 0x0006
FIELD_ORIENTATION = 0x0007
# Field 1 divides the base rate: packets every divider-th 100 Hz tick, 0 = polled.
BASE_RATE = 100.0  # Hz
RATE_DIVIDERS = (0, 1, 2, 4, 5, 10, 20, 25, 50)
BAUD_CODES = {0: 9600, 1: 19200, 2: 38400, 3: 57600, 4: 4800, 5: 115200, 6: 230400}
