"""NovAtel Superstar II firmware: message #20 (navigation data, LLA) from simulated fixes, the host's
binary requests and the #126 ACK (docs/devices.md#superstar-ii).

Requests (ID with bit 7 set) [ASSUMPTION, docs/devices.md#superstar-ii-requests, implemented exactly as
proposed there]: no data byte -> output that message continuously at the default 1 Hz; one data byte -> its
output interval: 0 = the default 1 Hz (gpsd's form, ``01 97 68 01 00 ..`` for #23), 1-60 = one message every
so many seconds, 255 = stop. Every request is answered with #126 [ASSUMPTION for its 5 data bytes, whose
meaning no source gives: the requested ID, 0 = accepted / 1 = not available here, then three zeros].
Continuous here: #20. #45 (version) is sent once after its ACK. Other IDs are not available.

#20 without a fix (before the first fix, in a tunnel, while reacquiring) [ASSUMPTION: how the receiver fills
the fields then is not documented]: the NAV mode code says so (0 "init required" after losing the fix, 1
"initialized" before the first, docs/devices.md#superstar-ii-messages), satellites used 0, operating mode 0
(gpsd takes a fix only with operating mode 3), the last position held (zeros before the first fix), velocities
0, HFOM/VFOM 9999 m, DOPs 99.9. UTC is valid throughout (the receiver keeps time on its RTC). The message
leaves the port ``LATENCY`` s after its epoch [ASSUMPTION].
"""

from __future__ import annotations

import math

import numpy as np

from drivers.frames import GPS_MODES, Frame, GpsFrame, MessageFrame
from drivers.superstar2 import Decoder, encode
from drivers.superstar2.messages import ACK, KIND, NAV_LLA, OP_MODE_NAVIGATION, REQUEST, VERSION
from firmware_sim.devices.base import Schedule, SimDevice
from firmware_sim.gps_model import SUPERSTAR2, GpsFixes, GpsModel

BAUD = 19200
LATENCY = 0.06  # s from the navigation epoch to the first byte of its #20
DEFAULT_INTERVAL = 1
STOP = 255
MAX_INTERVAL = 60
CONTINUOUS = (NAV_LLA,)
NO_FIX_FOM = 9999.0  # m
NO_FIX_DOP = 99.9
VERSION_FIELDS = {"main_sw": "SS2-SIM 1.00", "hw_part": "navhil-sim", "boot_sw": "BOOT 1.0",
                  "serial": "SIM0001", "device_type": 3}


class Superstar2(SimDevice):
    """A Superstar II reporting ``fixes`` (``t`` on the simulation clock), with UTC ``utc0`` (POSIX s) at
    t = 0. ``stored``: the position (lat, lon rad, height m) in its memory at power-up (zeros if None).
    ``model`` gives the DOP ratio for VDOP; ``outputs`` the power-up output intervals (message ID -> s),
    by default #20 at 1 Hz, as the rig runs it."""

    name = "superstar2"

    def __init__(self, fixes: GpsFixes, utc0: float, stored: tuple[float, float, float] | None = None,
                 model: GpsModel = SUPERSTAR2, outputs: dict[int, int] | None = None,
                 baud: int = BAUD) -> None:
        super().__init__(baud, Decoder())
        self.fixes = fixes
        self.utc0 = utc0
        self.outputs = dict({NAV_LLA: DEFAULT_INTERVAL} if outputs is None else outputs)
        self._vdop_ratio = model.vdop[0] / model.hdop[0]
        # The position a receiver without a fix reports: the last one it had, or the stored one.
        held = np.tile(np.asarray(stored or (0.0, 0.0, 0.0), float), (len(fixes.t), 1))
        pos = np.stack([fixes.lat, fixes.lon, fixes.height], axis=1)
        last = np.maximum.accumulate(np.where(fixes.valid, np.arange(len(fixes.t)), -1))
        held[last >= 0] = pos[last[last >= 0]]
        self._held = held

    @property
    def settings(self) -> dict[str, object]:
        return {"outputs": {f"#{i}": f"every {s} s" for i, s in sorted(self.outputs.items())},
                "baud": self.baud, "mode": "continuous" if self.outputs else "polled", "format": "binary"}

    def _due(self, t0: float, t1: float) -> Schedule:
        interval = self.outputs.get(NAV_LLA)
        if interval is None:
            return []
        t = self.fixes.t + LATENCY
        i0, i1 = np.searchsorted(t, [t0, t1])
        return [(float(t[k]), self.nav(k)) for k in range(i0, i1)
                if round(self.fixes.t[k]) % interval == 0]

    def nav(self, k: int) -> bytes:
        """The #20 bytes of epoch ``k``."""
        f = self.fixes
        lat, lon, height = self._held[k]
        extra = {"op_mode": 0}
        if f.valid[k]:
            ve, vn, vu = f.vel_enu[k]
            hfom, vfom, hdop = float(f.hfom[k]), float(f.vfom[k]), float(f.hdop[k])
            vdop = hdop * self._vdop_ratio
            extra["op_mode"] = OP_MODE_NAVIGATION
        else:
            ve = vn = vu = 0.0
            hfom = vfom = NO_FIX_FOM
            hdop = vdop = NO_FIX_DOP
        frame = GpsFrame("superstar2", KIND[NAV_LLA], None, lat=float(lat), lon=float(lon),
                         height=float(height), vel_enu=(float(ve), float(vn), float(vu)),
                         speed=math.hypot(ve, vn), track=math.atan2(ve, vn) % (2 * math.pi), hfom=hfom,
                         vfom=vfom, hdop=hdop, vdop=vdop, sats=int(f.sats[k]),
                         mode=GPS_MODES[int(f.mode[k])], utc=self.utc0 + round(float(f.t[k]), 6),
                         extra=extra)
        return encode(frame)

    def _command(self, frame: Frame, t: float) -> bytes:
        if not (isinstance(frame, MessageFrame) and frame.kind == REQUEST):
            return b""  # the receiver's own messages echoed back, or NMEA: nothing to answer
        msg_id, data = frame.fields["id"], bytes(frame.fields["data"])
        code = data[0] if data else 0
        available = msg_id in CONTINUOUS or msg_id == VERSION
        valid_code = code in (0, STOP) or 1 <= code <= MAX_INTERVAL
        ok = available and valid_code
        reply = _ack(msg_id, ok)
        if not ok:
            return reply
        if msg_id == VERSION:
            return reply + encode(MessageFrame("superstar2", KIND[VERSION], None, VERSION_FIELDS))
        if code == STOP:
            self.outputs.pop(msg_id, None)
        else:
            self.outputs[msg_id] = code or DEFAULT_INTERVAL
        return reply


def _ack(msg_id: int, accepted: bool) -> bytes:
    return encode(MessageFrame("superstar2", KIND[ACK], None, {"data": bytes([msg_id, 0 if accepted else 1,
                                                                              0, 0, 0])}))
