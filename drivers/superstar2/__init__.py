"""NovAtel Superstar II GPS receiver: its binary messages (SOH framing, 16-bit sum, little-endian data)
and the NMEA sentences it interleaves on the same port (docs/devices.md#superstar-ii)."""

from drivers.superstar2.codec import Decoder, encode, packet, request

__all__ = ["Decoder", "encode", "packet", "request"]
