"""Dumps of the devices, dumps with times (captures' raw channels, ``timestamp,hex`` text) and CAN logs
(candump ``.log``, ``.asc``, ``.blf``) into one capture: the raw channels, byte for byte, and the channels
the drivers decode from them (``navhil convert``, ``navhil batch --run convert``).

A dump without times gets them from the device's own time tags and its baud (``dumps.raw``); how, per
device, is in the capture's metadata (``devices.NAME.time``, and the counts in the ``navhil.convert``
record). Dumps without an absolute time start at t = 0, the first byte of the GPS dump where there is
one. A conversion that fails leaves no file behind.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from foxglove_schemas_protobuf.Log_pb2 import Log
from tqdm import tqdm

from drivers import registry
from drivers.j1939 import Decoder as J1939Decoder
from tools.capture import CAN_DEVICE, drive, raw_topic
from tools.capture.atomic import check_output
from tools.capture.codecs import LOG_LEVELS
from tools.capture.dumps import InputError
from tools.capture.dumps.canlog import read_can
from tools.capture.dumps.classify import Source, classify
from tools.capture.dumps.raw import Retimer, first_utc, pieces
from tools.capture.dumps.timed import read_timed
from tools.capture.reader import Capture, can_frames
from tools.capture.writer import CaptureWriter

LEVEL_NAMES = {v: k for k, v in LOG_LEVELS.items()} | {Log.FATAL: "error", Log.UNKNOWN: "info"}
POSIX_SINCE = 1e9  # s: timestamps at least this large are POSIX times (after 2001), smaller ones relative


def rated_devices() -> dict[str, registry.ByCounter | registry.ByRate]:
    """The devices whose dump times a rate gives (``--rate``), by the registry, with that timing."""
    return {n: t for n, d in registry.DEVICES.items()
            if isinstance(t := d.dump_timing, registry.ByCounter | registry.ByRate)}


def convert(inputs: Sequence[str | Path], output: str | Path, named: Sequence[tuple[str, str | Path]] = (),
            bauds: dict[str, int] | None = None, rates: dict[str, float] | None = None,
            progress: bool = False) -> dict[str, Any]:
    """Convert ``inputs`` (and the ``(device, file)`` pairs of ``named``) into the capture ``output``.
    ``bauds`` and ``rates`` (Hz) per device as ``--baud`` and ``--rate`` say. Returns a summary: {output,
    inputs: [per input: file, format, device, chosen, frames, ...], warnings}. Raises ``UserError``
    (and leaves nothing behind) when an input cannot be converted."""
    bauds = dict(bauds or {})
    rates = dict(rates or {})
    rated = rated_devices()
    if other := sorted(set(rates) - set(rated)):
        raise InputError(f"--rate places the dumps of {' and '.join(rated)} only, not {', '.join(other)}")
    output = Path(output)
    files = [(Path(p), None) for p in inputs] + [(Path(p), d) for d, p in named]
    if not files:
        raise InputError("nothing to convert: give input files")
    by_path = {}
    for path, device in files:  # a file named with --device and also listed is one input
        if by_path.get(path) is None:
            by_path[path] = device
    parts = [q for p in by_path if drive.is_drive(p) for q in drive.parts(p)]  # a drive's parts: inputs
    check_output(output, [*by_path, *parts], "capture")
    sources = [classify(p, d) for p, d in by_path.items()]
    with ExitStack() as opened:
        # each capture input opened once (its summary read once) for everything below
        captures = {s.path: opened.enter_context(Capture(s.path)) for s in sources if s.kind == "capture"}
        return _convert(sources, captures, output, by_path, bauds, rates, progress)


def _convert(sources: list[Source], captures: dict[Path, Capture], output: Path, by_path: dict[Path, Any],
             bauds: dict[str, int], rates: dict[str, float], progress: bool) -> dict[str, Any]:
    _check_devices(sources, captures)
    origin_ns, utc_origin = _origin(sources, captures, bauds)
    devices = {}
    for s in sources:
        if s.kind in ("raw", "timed"):
            baud = bauds.get(s.device, registry.get(s.device).baud)
            devices[s.device] = {"baud": baud, "file": s.path.name, "format": _FORMATS[s.kind],
                                 "chosen": s.chosen}
            if s.kind == "raw":
                devices[s.device]["time"] = Retimer(s.device, baud, utc_origin=utc_origin,
                                                    rate=rates.get(s.device)).placement.method
        elif s.kind == "can":
            devices["can"] = {"file": s.path.name, "format": _FORMATS["can"]}
    extra: dict[str, Any] = {}
    for s in sources:
        if s.kind == "capture":
            c = captures[s.path]
            devices = {**c.devices, **devices}
            extra = {k: v for k, v in c.metadata.items()
                     if k not in ("software", "origin_ns", "source", "devices")} | extra
    meta = {**extra, "devices": devices,
            "source": "convert " + " ".join(s.path.name for s in sources)}
    summary: dict[str, Any] = {"output": str(output), "inputs": [], "warnings": []}
    bar = tqdm(total=sum(s.size for s in sources), unit="B", unit_scale=True, desc="convert",
               disable=not progress or None, file=sys.stderr)
    writer = CaptureWriter(output, meta, origin_ns=origin_ns, inputs=list(by_path))
    try:
        job = _Job(writer, origin_ns, utc_origin, bauds, rates, bar, summary["warnings"], captures)
        for s in sources:
            summary["inputs"].append(_CONVERTERS[s.kind](job, s))
        writer.add_metadata("navhil.convert", {"inputs": json.dumps(summary["inputs"])})
        writer.close()
    except BaseException:
        writer.discard()
        raise
    finally:
        bar.close()
    return summary


@dataclass
class _Job:
    """What every input's conversion shares: the writer, the clock, the per-device options."""

    w: CaptureWriter
    origin_ns: int
    utc_origin: float | None  # POSIX s that GPS UTC tags count from (capture clock t = 0)
    bauds: dict[str, int]
    rates: dict[str, float]
    bar: Any  # tqdm, advanced by bytes read
    warnings: list[str]
    captures: dict[Path, Capture]  # the capture inputs, open

    def baud(self, device: str) -> int:
        return self.bauds.get(device, registry.get(device).baud)

    def t(self, ts: float) -> float:
        """An input's time stamp (POSIX s, or relative s) on the capture clock."""
        return ts - self.origin_ns / 1e9 if ts >= POSIX_SINCE else ts


_FORMATS = {"raw": "raw dump", "timed": "timestamp,hex dump", "can": "CAN log", "capture": "capture"}


def _check_devices(sources: list[Source], captures: dict[Path, Capture]) -> None:
    seen: dict[str, Path] = {}
    for s in sources:
        names = [s.device] if s.device else []
        if s.kind == "capture":
            names = captures[s.path].raw_devices()
        for name in names:
            if name in seen:
                raise InputError(f"{seen[name]} and {s.path} are both {name}: one input per device")
            seen[name] = s.path


def _origin(sources: list[Source], captures: dict[Path, Capture], bauds: dict[str, int]
            ) -> tuple[int, float | None]:
    """The capture clock's origin (POSIX ns of t = 0) and the POSIX time (s) that GPS UTC tags are
    placed against: a capture's own origin; else the first byte of a GPS dump from its first fix; else
    the first POSIX time of a timed input (whole second); else 0."""
    origin_ns: int | None = None
    for s in sources:
        if s.kind == "capture":
            origin_ns = captures[s.path].origin_ns
            break
    gps_utc = None
    for s in sources:
        if s.kind == "raw" and isinstance(registry.get(s.device).dump_timing, registry.ByUtc):
            gps_utc = first_utc(s.path, s.device, bauds.get(s.device, registry.get(s.device).baud))
    if origin_ns is None and gps_utc is not None:
        origin_ns = round(gps_utc * 1e9)
    if origin_ns is None:
        firsts = [t for s in sources if s.kind in ("timed", "can") and (t := first_time(s)) is not None]
        posix = [t for t in firsts if t >= POSIX_SINCE]
        origin_ns = math.floor(min(posix)) * 10**9 if posix else 0
    if origin_ns >= POSIX_SINCE * 1e9:
        return origin_ns, origin_ns / 1e9
    return origin_ns, gps_utc  # a relative clock: the GPS dump's first byte at t = 0


def first_time(source: Source) -> float | None:
    """The first time a timed input (text dump, CAN log) carries, without reading it all."""
    it: Iterator[Any] = read_timed(source.path) if source.kind == "timed" else read_can(source.path)
    for item in it:
        return float(item[0] if source.kind == "timed" else item.timestamp)
    return None


def _raw(job: _Job, s: Source) -> dict[str, Any]:
    w = job.w
    device = s.device
    retimer = Retimer(device, job.baud(device), utc_origin=job.utc_origin, rate=job.rates.get(device))
    t_end = 0.0
    for piece in pieces(s.path, job.bar):
        t_end = _or(w.decoded_columns(device, retimer.feed_columns(piece)), t_end)
    t_end = _or(w.decoded_columns(device, retimer.finish_columns()), t_end)
    stats = retimer.stats
    if not stats["frames"]:
        raise InputError(f"{s.path}: nothing decodes as {device} ({stats['bytes_in']} bytes, 0 frames, "
                         f"{stats['checksum_errors']} checksum errors): a dump of another device?")
    place = retimer.placement.as_dict()
    w.log(t_end, "info", f"{device} from {s.path.name}: times by {place['method']}", name=f"convert/{device}")
    w.log(t_end, "info", json.dumps(stats), name=f"decoder/{device}")
    if place["clamped"] or place["counter_resets"]:
        w.log(t_end, "warning", f"{device}: {place['clamped']} times raised to the line's pace, "
              f"{place['counter_resets']} counter resets", name=f"convert/{device}")
    return _entry(s, stats, time=place)


def _or(t: float | None, before: float) -> float:
    return before if t is None else t


def _timed(job: _Job, s: Source) -> dict[str, Any]:
    w = job.w
    device = s.device
    dec = registry.get(device).batch_decoder(job.baud(device))
    t_last = w.raw_through(device, dec, ((job.t(ts), None, data) for ts, data in read_timed(s.path)))
    t = 0.0 if t_last is None else t_last
    job.bar.update(s.size)
    stats = dec.stats.as_dict()
    if not stats["frames"]:
        raise InputError(f"{s.path}: nothing decodes as {device} ({stats['bytes_in']} bytes, 0 frames): "
                         "a dump of another device?")
    w.log(t, "info", json.dumps(stats), name=f"decoder/{device}")
    return _entry(s, stats)


def _can(job: _Job, s: Source) -> dict[str, Any]:
    w = job.w
    dec = J1939Decoder()
    n = 0
    t = 0.0
    for msg in read_can(s.path):
        t = job.t(msg.timestamp)
        w.can_read(dec, t, msg)
        n += 1
    w.finish_decoder(dec)
    job.bar.update(s.size)
    if not n:
        raise InputError(f"{s.path}: no CAN messages in it")
    stats = dec.stats.as_dict()
    w.log(t, "info", json.dumps(stats), name="decoder/can")
    return _entry(s, stats, messages=n)


def _capture(job: _Job, s: Source) -> dict[str, Any]:
    w = job.w
    c = job.captures[s.path]
    if not c.complete:
        job.warnings.append(f"{s.path} is truncated (no MCAP summary): converted what it holds up to "
                            "where it ends")
    shift = (c.origin_ns - job.origin_ns) / 1e9
    frames = 0
    stats = {}
    topics = c.topics()
    # every raw channel and solution read below, in one pass over the chunks
    c.prefetch([raw_topic(d) for d in c.raw_devices()]
               + [t for p in ("/truth", "/nav") if f"{p}/fix" in topics for t in (f"{p}/fix", f"{p}/pose")])
    for device in c.raw_devices():
        if device == CAN_DEVICE:
            dec: Any = J1939Decoder()
            # the recorded text kept byte for byte, each read and then its frames, as ``decoded`` one by one
            w.decoded_many(device, ((t + shift, data, can_frames(dec, t + shift, data))
                                    for t, data in c.raw(device)))
            w.finish_decoder(dec)
        else:
            # the delivery times go along, as they bound the decoder's spread
            reads = ((t + shift, None if t_read is None else t_read + shift, data)
                     for t, t_read, data in c.reads(device))
            try:
                dec = registry.get(device).batch_decoder(c.devices.get(device, {}).get("baud"))
            except registry.UnknownDevice:  # kept byte for byte; this version cannot decode it
                for t, t_read, data in reads:
                    w.raw(device, t, data, t_read)
                continue
            columns = c.read_columns(device, shift) if hasattr(dec, "feed_reads") else None
            if columns is not None:
                w.raw_columns_through(device, dec, *columns)
            else:
                w.raw_through(device, dec, reads)
        stats[device] = dec.stats.as_dict()
        frames += stats[device]["frames"]
        w.log(shift, "info", json.dumps(stats[device]), name=f"decoder/{device}")
    for kind, prefix in (("truth", "/truth"), ("nav", "/nav")):
        if f"{prefix}/fix" in topics:
            rows = c.solutions(kind)
            w.solution_columns(kind if kind == "truth" else "navhil", kind, rows["t"] + shift, rows["lat"],
                               rows["lon"], rows["height"], rows["vel_enu"], rows["roll"], rows["pitch"],
                               rows["heading"])
    if "/diagnostics" in topics:
        for t, log in c.decoded("/diagnostics"):
            w.log(t + shift, LEVEL_NAMES.get(log.level, "info"), log.message, name=log.name or "navhil")
    job.bar.update(s.size)
    return _entry(s, {"frames": frames}, decoders=stats)


def _entry(s: Source, stats: dict[str, Any], **more: Any) -> dict[str, Any]:
    return {"file": s.path.name, "format": _FORMATS[s.kind], "device": s.device or "", "chosen": s.chosen,
            "frames": stats["frames"], "stats": stats, **more}


_CONVERTERS = {"raw": _raw, "timed": _timed, "can": _can, "capture": _capture}
