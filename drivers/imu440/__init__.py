"""MEMSIC / Crossbow IMU-440 ("440 series") serial protocol: 0x5555 framing, CRC-16/AUG-CCITT,
big-endian payloads (docs/devices.md#imu-440)."""

from drivers.imu440.codec import COUNTER_MODULUS, Decoder, encode, packet
from drivers.imu440.crc import crc16

__all__ = ["COUNTER_MODULUS", "Decoder", "crc16", "encode", "packet"]
