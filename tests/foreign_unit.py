"""A small logging unit that is not navhil: written only against the bench's public contract, with none
of navhil's code. It opens ``DIR/imu440`` (115200 8N1), ``DIR/superstar2`` (19200), ``DIR/kvh`` (read and
dropped: the bench starts once a unit holds every port) and ``DIR/out-can`` (an slcan adapter, through
python-can). It finds the IMU-440's S1 packets itself (``55 55 'S1' len payload CRC-16/AUG-CCITT``) and for
each good one sends a J1939 ARI (PGN 0xF02A) from source address 0x99 carrying the packet's first eight
payload bytes; and the Superstar II's message #20 (``01 14 EB len data sum16``): for each epoch with a
fix (operating mode 3) a VP1 (PGN 0xFEF3) with its latitude and longitude (1e-7 deg, offset -210), and,
where ``DIR/out-gga`` exists, an NMEA GGA sentence of the same fix on it (19200 baud).
SIGINT or SIGTERM ends it with exit 0, and so do its ports going away (the bench ended);
``--die-after S`` makes it exit 3 after S seconds (a unit that dies mid-run); ``--chatter N`` sends N
more frames (id 0x7FF, no data) after each ARI, a busy output. Like most senders it never reads its CAN
port.

    python tests/foreign_unit.py DIR [--die-after S] [--chatter N]
"""

from __future__ import annotations

import argparse
import binascii
import math
import os
import signal
import struct
import sys
import time

import can
import serial

ARI_ID = (6 << 26) | (0xF02A << 8) | 0x99  # priority 6, PGN 0xF02A (ARI), source 0x99
VP1_ID = (6 << 26) | (0xFEF3 << 8) | 0x99
CHATTER_ID = 0x7FF
HEADER = b"\x55\x55S1"
NAV = b"\x01\x14\xeb"  # SOH, message 20, its complement


def fixes(buf: bytearray) -> list[tuple[float, float]]:
    """(lat, lon) degrees of the #20 epochs with a fix whole in ``buf`` (consumed)."""
    out = []
    while True:
        i = buf.find(NAV)
        if i < 0 or len(buf) < i + 4 or len(buf) < i + 4 + buf[i + 3] + 2:
            if i < 0:
                del buf[:max(0, len(buf) - 2)]
            else:
                del buf[:i]
            return out
        n = buf[i + 3]
        end = i + 4 + n + 2
        if sum(buf[i:i + 4 + n]) & 0xFFFF != int.from_bytes(buf[i + 4 + n:end], "little") or n < 69:
            del buf[:i + 1]
            continue
        data = bytes(buf[i + 4:i + 4 + n])
        del buf[:end]
        lat, lon = struct.unpack_from("<dd", data, 14)
        if data[68] & 0x0F == 3:
            out.append((math.degrees(lat), math.degrees(lon)))


def gga(lat: float, lon: float) -> bytes:
    """``$GPGGA`` of a fix: degrees and minutes to 1e-5, quality 1, no time or altitude."""
    def angle(v: float, width: int, signs: str) -> str:
        a = abs(v)
        return f"{int(a):0{width}d}{(a - int(a)) * 60:08.5f},{signs[v < 0]}"

    body = f"GPGGA,,{angle(lat, 2, 'NS')},{angle(lon, 3, 'EW')},1,08,1.0,,M,,M,,"
    check = 0
    for c in body.encode():
        check ^= c
    return f"${body}*{check:02X}\r\n".encode()


def vp1(lat: float, lon: float) -> bytes:
    return struct.pack("<II", round((lat + 210) / 1e-7), round((lon + 210) / 1e-7))


def packets(buf: bytearray) -> list[bytes]:
    """The S1 payloads whole in ``buf`` (consumed); bytes before a header or a bad packet are dropped."""
    out = []
    while True:
        i = buf.find(HEADER)
        if i < 0:
            del buf[:max(0, len(buf) - 3)]
            return out
        if len(buf) < i + 5:
            del buf[:i]
            return out
        n = buf[i + 4]
        end = i + 5 + n + 2
        if len(buf) < end:
            del buf[:i]
            return out
        body = bytes(buf[i + 2:i + 5 + n])
        crc = int.from_bytes(buf[i + 5 + n:end], "big")
        if binascii.crc_hqx(body, 0x1D0F) == crc:
            out.append(body[3:])
            del buf[:end]
        else:
            del buf[:i + 1]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("ports")
    ap.add_argument("--die-after", type=float)
    ap.add_argument("--chatter", type=int, default=0)
    args = ap.parse_args()
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    port = serial.Serial(os.path.join(args.ports, "imu440"), 115200, timeout=0.05)
    others = [serial.Serial(os.path.join(args.ports, name), baud, timeout=0)
              for name, baud in (("superstar2", 19200), ("kvh", 4800))]
    out_gga = os.path.join(args.ports, "out-gga")
    gga_port = serial.Serial(out_gga, 19200, timeout=0) if os.path.exists(out_gga) else None
    bus = can.Bus(interface="slcan", channel=os.path.join(args.ports, "out-can"), bitrate=500000,
                  sleep_after_open=0)
    start = time.monotonic()
    buf = bytearray()
    gps = bytearray()
    try:
        while not stop:
            if args.die_after is not None and time.monotonic() - start > args.die_after:
                os._exit(3)
            buf += port.read(port.in_waiting or 1)
            gps += others[0].read(others[0].in_waiting)
            others[1].read(others[1].in_waiting)
            for lat, lon in fixes(gps):
                bus.send(can.Message(arbitration_id=VP1_ID, is_extended_id=True, data=vp1(lat, lon)))
                if gga_port is not None:
                    gga_port.write(gga(lat, lon))
            for payload in packets(buf):
                bus.send(can.Message(arbitration_id=ARI_ID, is_extended_id=True, data=payload[:8]))
                for _ in range(args.chatter):
                    bus.send(can.Message(arbitration_id=CHATTER_ID, is_extended_id=False, data=b""))
    except (serial.SerialException, can.CanError, OSError):
        pass  # the bench has closed its ends: the run is over
    finally:
        for p in (port, *others, *([gga_port] if gga_port is not None else [])):
            p.close()
        try:
            bus.shutdown()
        except (can.CanError, serial.SerialException, OSError):
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
