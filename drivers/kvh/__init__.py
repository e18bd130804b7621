"""KVH C100 compass engine: NMEA heading sentences, the ``=b/=t/=r`` host commands and the ``>`` reply
(docs/devices.md#kvh-c100)."""

from drivers.kvh.codec import Decoder, encode

__all__ = ["Decoder", "encode"]
