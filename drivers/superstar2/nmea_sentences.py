"""The receiver's NMEA-0183 sentences GGA, RMC, VTG and GSA <-> ``GpsFrame``
(docs/devices.md#superstar-ii-nmea).

A sentence's kind is its type (``GGA`` ...), its talker (any two letters, ``GP`` for this receiver)
is kept in ``extra``. Fields a sentence lacks are None in the frame; an empty field is None too.
What has no place in ``GpsFrame`` (GGA fix quality and geoid separation, RMC status and magnetic
variation, FAA mode letters, GSA PRNs ...) goes to ``extra``. Sentences say little about 2-D vs 3-D:
GGA gives 3-D when it has an altitude, RMC/VTG give 2-D as gpsd does, GSA says it outright.

The encoder prints at fixed resolutions (``DECIMALS``); a frame comes back from its sentence to that
resolution, and the raw codes kept in ``extra`` are reused whenever they agree with the frame's mode.
"""

from __future__ import annotations

import calendar
import math
import time
from collections.abc import Callable, Sequence
from functools import lru_cache
from typing import Any

from drivers import nmea
from drivers.frames import GpsFrame
from drivers.superstar2.fastframe import builder

KNOT = 1852.0 / 3600.0  # m/s
KMH = 1.0 / 3.6  # m/s
SENTENCES = ("GGA", "RMC", "VTG", "GSA")
N_GSA_PRNS = 12
# Printed resolution of the encoder: digits after the decimal point.
DECIMALS = {"time": 2, "minutes": 5, "alt": 2, "dop": 1, "speed": 3, "angle": 2, "age": 1}
_DEG = math.pi / 180.0
_gps_frame = builder(GpsFrame)


def decode(fields: Sequence[str], t: float | None, device: str) -> GpsFrame | None:
    """The frame of one sentence (``fields`` with the address first), None for a sentence type this
    module does not know. Raises ValueError when a field does not parse."""
    addr = fields[0]
    if len(addr) != 5 or not addr[:2].isalpha():
        return None
    parse = _DECODERS.get(addr[2:])
    if parse is None:
        return None
    return parse(fields, t, device, addr[:2])


def encode(frame: GpsFrame) -> bytes:
    """The sentence (``$`` ... ``*hh`` CR LF) of a frame of kind GGA, RMC, VTG or GSA."""
    body = _ENCODERS[frame.kind](frame)
    return nmea.sentence(frame.extra.get("talker", "GP") + frame.kind + "," + ",".join(body))


# -- field parsing ------------------------------------------------------------------------------------
def _num(s: str) -> float | None:
    return float(s) if s else None


def _int(s: str) -> int | None:
    return int(s) if s else None


def _field(fields: Sequence[str], k: int) -> str | None:
    """Field ``k`` (1-based after the address), None when the sentence is shorter."""
    return fields[k] if k < len(fields) else None


def _angle(value: str, hemi: str, pos: str, neg: str) -> float | None:
    """``[d]ddmm.mmmm`` + hemisphere letter -> rad."""
    if not value:
        return None
    x = float(value)
    deg = x // 100.0
    if hemi not in (pos, neg) or not 0.0 <= x - deg * 100.0 < 60.0 or deg > 180.0:
        raise ValueError(f"bad angle {value!r} {hemi!r}")
    rad = (deg + (x - deg * 100.0) / 60.0) * _DEG
    return -rad if hemi == neg else rad


def _time_of_day(s: str) -> float | None:
    if not s:
        return None
    h, m, sec = int(s[0:2]), int(s[2:4]), float(s[4:])
    if len(s) < 6 or h > 23 or m > 59 or not 0.0 <= sec < 61.0:
        raise ValueError(f"bad time {s!r}")
    return h * 3600 + m * 60 + sec


@lru_cache(maxsize=16)
def _date(s: str) -> float:
    """``ddmmyy`` -> POSIX seconds of its midnight; two-digit years are 1980-2079 (GPS era)."""
    if len(s) != 6 or not s.isdigit():
        raise ValueError(f"bad date {s!r}")
    yy, month, day = int(s[4:6]), int(s[2:4]), int(s[0:2])
    year = yy + (1900 if yy >= 80 else 2000)
    if not (1 <= month <= 12 and 1 <= day <= calendar.monthrange(year, month)[1]):
        raise ValueError(f"bad date {s!r}")
    return float(calendar.timegm((year, month, day, 0, 0, 0)))


# -- field printing -----------------------------------------------------------------------------------
def _fmt(v: float | None, what: str) -> str:
    return "" if v is None else f"{v:.{DECIMALS[what]}f}"


def _fmt_int(v: int | None, width: int = 1) -> str:
    return "" if v is None else f"{v:0{width}d}"


def _fmt_angle(rad: float | None, deg_digits: int, pos: str, neg: str) -> tuple[str, str]:
    if rad is None:
        return "", ""
    scale = 10 ** DECIMALS["minutes"]
    units = round(abs(math.degrees(rad)) * 60.0 * scale)  # integer count of the printed minute step
    deg, rem = divmod(units, 60 * scale)
    minutes, frac = divmod(rem, scale)
    text = f"{deg:0{deg_digits}d}{minutes:02d}.{frac:0{DECIMALS['minutes']}d}"
    return text, (neg if math.copysign(1.0, rad) < 0 else pos)  # -0.0 keeps its S / W


def _fmt_time(tod: float | None) -> str:
    if tod is None:
        return ""
    scale = 10 ** DECIMALS["time"]
    h, rem = divmod(round(tod * scale), 3600 * scale)
    m, rem = divmod(rem, 60 * scale)
    s, frac = divmod(rem, scale)
    return f"{h:02d}{m:02d}{s:02d}.{frac:0{DECIMALS['time']}d}"


def _fmt_deg(rad: float | None) -> str:
    return "" if rad is None else _fmt(math.degrees(rad), "angle")


def _kept(frame: GpsFrame, keys: Sequence[str], mode_of: Callable[..., str], derive: Callable[[], Any]
          ) -> Any:
    """The raw codes kept in ``extra`` under ``keys`` if they still give the frame's mode, else new
    ones derived from the mode (a frame built by hand, or one whose mode was changed)."""
    ex = frame.extra
    if all(k in ex for k in keys):
        kept = tuple(ex[k] for k in keys)
        if mode_of(*kept) == frame.mode:
            return kept if len(keys) > 1 else kept[0]
    return derive()


# -- GGA: time, position, fix quality, satellites, HDOP, altitude MSL ---------------------------------
# navigation modes by a sentence's code; an empty field (None) is in no table, so ``.get`` gives "none"
_Modes = dict[int | None, str]
_GGA_3D: _Modes = {1: "3d", 3: "3d", 2: "dgps-3d", 4: "dgps-3d", 5: "dgps-3d", 6: "dead-reckoning"}
_GGA_2D: _Modes = {1: "2d", 3: "2d", 2: "dgps-2d", 4: "dgps-2d", 5: "dgps-2d", 6: "dead-reckoning"}
_QUALITY_OF_MODE = {"none": 0, "init": 0, "2d": 1, "3d": 1, "dgps-2d": 2, "dgps-3d": 2,
                    "dead-reckoning": 6, "base": 1}


def _gga_mode(quality: int | None, has_alt: bool) -> str:
    return (_GGA_3D if has_alt else _GGA_2D).get(quality, "none")


def _dec_gga(f: Sequence[str], t: float | None, device: str, talker: str) -> GpsFrame:
    if len(f) < 15:
        raise ValueError("GGA has 14 fields")
    quality = _int(f[6])
    height = _num(f[9])
    extra = {"talker": talker, "quality": quality, "geoid_sep": _num(f[11]), "dgps_age": _num(f[13]),
             "dgps_station": f[14] or None}
    return _gps_frame(device, "GGA", t, lat=_angle(f[2], f[3], "N", "S"), lon=_angle(f[4], f[5], "E", "W"),
                      height=height, hdop=_num(f[8]), sats=_int(f[7]),
                      mode=_gga_mode(quality, height is not None), tod=_time_of_day(f[1]), extra=extra)


def _enc_gga(fr: GpsFrame) -> list[str]:
    ex = fr.extra
    quality = _kept(fr, ("quality",), lambda q: _gga_mode(q, fr.height is not None),
                    lambda: _QUALITY_OF_MODE[fr.mode])
    return [_fmt_time(fr.tod), *_fmt_angle(fr.lat, 2, "N", "S"), *_fmt_angle(fr.lon, 3, "E", "W"),
            _fmt_int(quality), _fmt_int(fr.sats, 2), _fmt(fr.hdop, "dop"), _fmt(fr.height, "alt"), "M",
            _fmt(ex.get("geoid_sep"), "alt"), "M", _fmt(ex.get("dgps_age"), "age"),
            ex.get("dgps_station") or ""]


# -- RMC: date and time, status, position, speed, track, magnetic variation ---------------------------
_FAA_MODE = {"A": "2d", "D": "dgps-2d", "E": "dead-reckoning", "N": "none"}
_FAA_OF_MODE = {"none": "N", "init": "N", "2d": "A", "3d": "A", "dgps-2d": "D", "dgps-3d": "D",
                "dead-reckoning": "E", "base": "A"}


def _rmc_mode(status: str, faa: str | None) -> str:
    if status != "A":
        return "none"
    return _FAA_MODE.get(faa or "A", "none")


def _dec_rmc(f: Sequence[str], t: float | None, device: str, talker: str) -> GpsFrame:
    if len(f) < 12:
        raise ValueError("RMC has at least 11 fields")
    tod = _time_of_day(f[1])
    utc = None
    if f[9] and tod is not None:
        utc, tod = _date(f[9]) + tod, None
    knots, track, var = _num(f[7]), _num(f[8]), _num(f[10])
    if var is not None and f[11] == "W":
        var = -var
    faa = _field(f, 12)
    extra = {"talker": talker, "status": f[2], "magvar": None if var is None else var * _DEG, "faa_mode": faa}
    return _gps_frame(device, "RMC", t, lat=_angle(f[3], f[4], "N", "S"), lon=_angle(f[5], f[6], "E", "W"),
                      speed=None if knots is None else knots * KNOT,
                      track=None if track is None else track * _DEG, mode=_rmc_mode(f[2], faa), utc=utc,
                      tod=tod, extra=extra)


def _split_utc(utc: float) -> tuple[str, str]:
    """POSIX seconds -> (``hhmmss.ss``, ``ddmmyy``), rounded once so midnight never splits."""
    scale = 10 ** DECIMALS["time"]
    days, ticks = divmod(round(utc * scale), 86400 * scale)
    g = time.gmtime(days * 86400)
    return _fmt_time(ticks / scale), f"{g.tm_mday:02d}{g.tm_mon:02d}{g.tm_year % 100:02d}"


def _enc_rmc(fr: GpsFrame) -> list[str]:
    ex = fr.extra
    status, faa = _kept(fr, ("status", "faa_mode"), _rmc_mode,
                        lambda: ("V" if fr.mode in ("none", "init") else "A", _FAA_OF_MODE[fr.mode]))
    hhmmss, date = _split_utc(fr.utc) if fr.utc is not None else (_fmt_time(fr.tod), "")
    var = ex.get("magvar")
    var_text, var_side = ("", "") if var is None else (_fmt_deg(abs(var)), "W" if math.copysign(1.0, var) < 0
                                                       else "E")
    body = [hhmmss, status, *_fmt_angle(fr.lat, 2, "N", "S"), *_fmt_angle(fr.lon, 3, "E", "W"),
            _fmt(None if fr.speed is None else fr.speed / KNOT, "speed"), _fmt_deg(fr.track), date,
            var_text, var_side]
    return body if faa is None else [*body, faa]


# -- VTG: track true and magnetic, speed in knots and km/h ---------------------------------------------
def _vtg_mode(faa: str | None) -> str:
    return "none" if faa is None else _FAA_MODE.get(faa, "none")


def _dec_vtg(f: Sequence[str], t: float | None, device: str, talker: str) -> GpsFrame:
    if len(f) < 9:
        raise ValueError("VTG has at least 8 fields")
    track, mag, knots, kmh = _num(f[1]), _num(f[3]), _num(f[5]), _num(f[7])
    speed = kmh * KMH if kmh is not None else (None if knots is None else knots * KNOT)
    faa = _field(f, 9)
    extra = {"talker": talker, "track_mag": None if mag is None else mag * _DEG, "faa_mode": faa}
    return _gps_frame(device, "VTG", t, speed=speed, track=None if track is None else track * _DEG,
                      mode=_vtg_mode(faa), extra=extra)


def _enc_vtg(fr: GpsFrame) -> list[str]:
    faa = _kept(fr, ("faa_mode",), _vtg_mode, lambda: None if fr.mode == "none" else _FAA_OF_MODE[fr.mode])
    sp = fr.speed
    knots, kmh = (None, None) if sp is None else (sp / KNOT, sp / KMH)
    body = [_fmt_deg(fr.track), "T", _fmt_deg(fr.extra.get("track_mag")), "M", _fmt(knots, "speed"), "N",
            _fmt(kmh, "speed"), "K"]
    return body if faa is None else [*body, faa]


# -- GSA: selection mode, fix type, PRNs used, PDOP/HDOP/VDOP ----------------------------------------
_GSA_MODE: _Modes = {2: "2d", 3: "3d"}
_FIX_OF_MODE = {"none": 1, "init": 1, "2d": 2, "dgps-2d": 2, "dead-reckoning": 2, "3d": 3, "dgps-3d": 3,
                "base": 3}


def _gsa_mode(fix: int | None) -> str:
    return _GSA_MODE.get(fix, "none")


def _dec_gsa(f: Sequence[str], t: float | None, device: str, talker: str) -> GpsFrame:
    if len(f) < 18:
        raise ValueError("GSA has 17 fields")
    fix = _int(f[2])
    prns = tuple(_int(p) for p in f[3:3 + N_GSA_PRNS])
    return _gps_frame(device, "GSA", t, pdop=_num(f[15]), hdop=_num(f[16]), vdop=_num(f[17]),
                      sats=sum(p is not None for p in prns), mode=_gsa_mode(fix),
                      extra={"talker": talker, "selection": f[1], "fix": fix, "prns": prns})


def _enc_gsa(fr: GpsFrame) -> list[str]:
    fix = _kept(fr, ("fix",), _gsa_mode, lambda: _FIX_OF_MODE[fr.mode])
    prns = tuple(fr.extra.get("prns", ()))
    if len(prns) > N_GSA_PRNS:
        raise ValueError(f"GSA lists at most {N_GSA_PRNS} PRNs")
    prns += (None,) * (N_GSA_PRNS - len(prns))
    return [fr.extra.get("selection", "A"), _fmt_int(fix), *(_fmt_int(p, 2) for p in prns),
            _fmt(fr.pdop, "dop"), _fmt(fr.hdop, "dop"), _fmt(fr.vdop, "dop")]


_DECODERS: dict[str, Callable[[Sequence[str], float | None, str, str], GpsFrame]] = {
    "GGA": _dec_gga, "RMC": _dec_rmc, "VTG": _dec_vtg, "GSA": _dec_gsa}
_ENCODERS: dict[str, Callable[[GpsFrame], list[str]]] = {
    "GGA": _enc_gga, "RMC": _enc_rmc, "VTG": _enc_vtg, "GSA": _enc_gsa}
