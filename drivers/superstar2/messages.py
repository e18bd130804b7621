"""The Superstar II binary message table (docs/devices.md#superstar-ii-messages; names after the firmware
reference manual OM-20000086 where its transcript shows them, after gpsd/RTKLIB otherwise).

Frame kinds are ``ss2-<id>``; a host request (ID with bit 7 set) is kind ``request``. Values are SI:
angles in rad, times in s, speeds in m/s, C/N0 in dB-Hz. Bits whose meaning no source gives are kept
as integers or bytes so that every message encodes back to the bytes it came from.
"""

from __future__ import annotations

import math
import struct
from typing import Any

from drivers.binary import Field, Message
from drivers.frames import GpsFrame, MessageFrame

SOH = 0x01
REQUEST_BIT = 0x80

NAV_LLA, NAV_ECEF, MEASUREMENTS, CHANNELS, VERSION, ACK = 20, 21, 23, 33, 45, 126
KIND = {i: f"ss2-{i}" for i in (NAV_LLA, NAV_ECEF, MEASUREMENTS, CHANNELS, VERSION, ACK)}
ID_OF = {k: i for i, k in KIND.items()}
REQUEST = "request"

# Data length N of each fixed-size message; #23 is 11 + 11 n (MEASUREMENT_* below).
DATA_LENGTH = {NAV_LLA: 71, NAV_ECEF: 79, CHANNELS: 61, VERSION: 95, ACK: 5}
MEASUREMENT_HEADER = 11
MEASUREMENT_SIZE = 11
MAX_REQUEST_DATA = 1

# NAV mode code (low 5 bits of #20 byte 66) -> frames.GPS_MODES; codes 7 and 9-31 are not defined.
MODE_OF_CODE = {0: "none", 1: "init", 2: "3d", 3: "2d", 4: "dgps-3d", 5: "dgps-2d", 6: "dead-reckoning",
                8: "base"}
CODE_OF_MODE = {m: c for c, m in MODE_OF_CODE.items()}
OP_MODE_NAVIGATION = 3  # low nibble of #20 byte 68 that gpsd requires before it takes a fix

DEG = math.pi / 180.0
SLEW = 1.75e-7  # s per count of #23's time slew (RTKLIB)
CODE_PHASE = 1.0 / 2095104000.0  # s per count of #23's code phase (RTKLIB)
CARRIER_PHASE = 1.0 / 1024.0  # cycles per count of #23's carrier phase (RTKLIB)
CN0_23 = 0.25  # dB-Hz per count in #23
SBAS_PRN_BASE = 87  # #33: PRN field 0 means SBAS, PRN = (byte d >> 1) + 87 (gpsd)

# -- #20 navigation data, user coordinates ------------------------------------------------------------
# Raw bit-packed and date fields land under their wire names and are turned into utc / mode / sats /
# extra by the codec; the rest map straight onto GpsFrame (vel_enu = east, north, up). The frame's
# extra: utc_uncorrected (hours bit 5), hours_reserved (bits 6-7), utc_seconds (the wire's seconds,
# which utc alone cannot give back bit for bit), nav_mode (0-31) and confidence (0-7), sv_flags (upper
# nibble of svsUsed), op_mode, reserved; and utc_invalid = (year, month, day, hour, minute) when those
# are no real UTC time (a receiver before its first fix), utc then being None.
def _raw(name: str, wire: str) -> Field:
    return Field(name, wire, 1.0, name)


NAV_LLA_FIELDS = [
    _raw("utcHours", "U1"),  # bits 0-4 hours, bit 5 "not corrected by UTC parameters", 6-7 reserved
    _raw("utcMinutes", "U1"),
    _raw("utcSeconds", "F8"),
    _raw("utcDay", "U1"),
    _raw("utcMonth", "U1"),
    _raw("utcYear", "U2"),
    Field("latitude", "F8", 1.0, "lat"),
    Field("longitude", "F8", 1.0, "lon"),
    Field("altitude", "F4", 1.0, "height"),
    Field("groundSpeed", "F4", 1.0, "speed"),
    Field("trackAngle", "F4", 1.0, "track"),
    Field("northVelocity", "F4", 1.0, "vel_enu[1]"),
    Field("eastVelocity", "F4", 1.0, "vel_enu[0]"),
    Field("verticalVelocity", "F4", 1.0, "vel_enu[2]"),
    Field("HFOM", "F4", 1.0, "hfom"),
    Field("VFOM", "F4", 1.0, "vfom"),
    Field("HDOP", "U2", 0.1, "hdop"),
    Field("VDOP", "U2", 0.1, "vdop"),
    _raw("navMode", "U1"),  # bits 0-4 NAV mode code, 5-7 solution confidence level
    _raw("svsUsed", "U1"),  # bits 0-3 satellites used, 4-7 not identified
    _raw("operatingMode", "U1"),
    _raw("reserved", "U2"),
]


# -- #23 measurement block ----------------------------------------------------------------------------
_MEAS = struct.Struct("<BBIIB")


def _dec_measurements(tail: bytes) -> dict[str, Any]:
    meas = []
    for prn_byte, cn0, code, carrier, lock in _MEAS.iter_unpack(tail):
        meas.append({"prn": (prn_byte & 0x1F) + 1, "sbas": bool(prn_byte & 0x20), "flags": prn_byte >> 6,
                     "cn0": cn0 * CN0_23, "code_phase": code * CODE_PHASE,
                     "carrier_phase": (carrier >> 2) * CARRIER_PHASE, "slip": carrier & 1,
                     "carrier_bit1": (carrier >> 1) & 1, "lock": lock})
    return {"measurements": tuple(meas)}


def _enc_measurements(f: Any) -> bytes:
    out = bytearray()
    for m in f.get("measurements", ()):
        prn_byte = ((m["prn"] - 1) & 0x1F) | (0x20 if m["sbas"] else 0) | (m["flags"] << 6)
        carrier = (round(m["carrier_phase"] / CARRIER_PHASE) << 2) | (m["carrier_bit1"] << 1) | m["slip"]
        out += _MEAS.pack(prn_byte, round(m["cn0"] / CN0_23), round(m["code_phase"] / CODE_PHASE),
                          carrier, m["lock"])
    return bytes(out)


# -- #33 channel status -------------------------------------------------------------------------------
_CHANNEL = struct.Struct("<BbBBB")
N_CHANNELS = 12


def _dec_channels(tail: bytes) -> dict[str, Any]:
    """12 records (a, elevation, azimuth low byte, d, C/N0); a = PRN (bits 0-4) + status (bits 5-7,
    5 and 6 both set = used in the solution); d = azimuth bit 8 + ``aux`` (bits 1-7, the SBAS PRN - 87
    when the PRN field is 0). gpsd adds d's bit 0 as 2 degrees; a 9th azimuth bit is the reading that
    covers 0-359 degrees, so that is what is used here."""
    chans = []
    for a, elev, az_lo, d, cn0 in _CHANNEL.iter_unpack(tail):
        prn = a & 0x1F or (d >> 1) + SBAS_PRN_BASE
        chans.append({"prn": prn, "status": a >> 5, "elevation": elev * DEG,
                      "azimuth": (az_lo | (d & 1) << 8) * DEG, "aux": d >> 1, "cn0": cn0})
    return {"channels": tuple(chans)}


def _enc_channels(f: Any) -> bytes:
    out = bytearray()
    chans = f.get("channels", ())
    if len(chans) != N_CHANNELS:
        raise ValueError(f"ss2-33 has {N_CHANNELS} channel records, not {len(chans)}")
    for c in chans:
        az = round(c["azimuth"] / DEG)
        gps = 1 <= c["prn"] <= 0x1F
        aux = c["aux"] if gps else c["prn"] - SBAS_PRN_BASE
        out += _CHANNEL.pack((c["prn"] if gps else 0) | c["status"] << 5, round(c["elevation"] / DEG),
                             az & 0xFF, (aux << 1) | (az >> 8), c["cn0"])
    return bytes(out)


# -- #45 hardware / software version ------------------------------------------------------------------
# Text regions at gpsd's offsets (main software at data 0, hardware part 14, boot software 32, serial
# number 69) and the device type byte at 94 (3 = Superstar II). The region ends are an assumption:
# each runs to the next one, NUL padded; a string keeps any byte except trailing NULs.
VERSION_TEXT = (("main_sw", 0, 14), ("hw_part", 14, 18), ("boot_sw", 32, 37), ("serial", 69, 25))
DEVICE_TYPE_OFFSET = 94


def _dec_version(tail: bytes) -> dict[str, Any]:
    out: dict[str, Any] = {name: tail[a:a + n].rstrip(b"\0").decode("latin-1") for name, a, n in VERSION_TEXT}
    out["device_type"] = tail[DEVICE_TYPE_OFFSET]
    return out


def _enc_version(f: Any) -> bytes:
    out = bytearray()
    for name, _, n in VERSION_TEXT:
        text = f.get(name, "").encode("latin-1")
        if len(text) > n:
            raise ValueError(f"ss2-45 {name} is longer than {n} bytes")
        out += text.ljust(n, b"\0")
    return bytes(out) + bytes([f.get("device_type", 3)])


# -- raw tails ----------------------------------------------------------------------------------------
def _dec_data(tail: bytes) -> dict[str, Any]:
    return {"data": tail}


def _enc_data(f: Any) -> bytes:
    return bytes(f.get("data", b""))


MESSAGES = [
    Message(KIND[NAV_LLA], GpsFrame, NAV_LLA_FIELDS),
    # #21: only GPS time is pinned (RTKLIB); the other 69 bytes (ECEF solution) stay raw in ``data``.
    Message(KIND[NAV_ECEF], MessageFrame, [Field("TOW", "F8", 1.0, "tow"), Field("week", "U2", 1, "week")],
            _dec_data, _enc_data),
    Message(KIND[MEASUREMENTS], MessageFrame,
            [Field("timeSlew", "I1", SLEW, "time_slew"), Field("reserved", "U1", 1, "reserved"),
             Field("nMeasurements", "U1", 1, "count"), Field("measurementTime", "F8", 1.0, "tow")],
            _dec_measurements, _enc_measurements),
    Message(KIND[CHANNELS], MessageFrame, [Field("reserved", "U1", 1, "reserved")],
            _dec_channels, _enc_channels),
    Message(KIND[VERSION], MessageFrame, [], _dec_version, _enc_version),
    Message(KIND[ACK], MessageFrame, [], _dec_data, _enc_data),  # 5 bytes, meaning not documented
    Message(REQUEST, MessageFrame, [], _dec_data, _enc_data),
]
