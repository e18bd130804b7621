"""What an input of ``navhil convert`` is: an MCAP capture, a CAN log, a ``timestamp,hex`` dump or a raw
byte dump, and which device a dump came from. A dump's device is named (``--device NAME=FILE``) or
guessed: each registry decoder reads the first 64 KiB, and the one with frames and no checksum errors
(most frames first) wins."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from drivers import registry
from tools.capture import drive
from tools.capture.dumps import InputError
from tools.capture.dumps.canlog import CAN_SUFFIXES, is_can_log
from tools.capture.dumps.raw import OFFSET_BAUD
from tools.capture.dumps.timed import looks_timed, sample
from tools.capture.mcap_scan import MAGIC

HEAD = 64 * 1024  # bytes a device guess reads


@dataclass
class Source:
    """One input of a conversion. ``kind``: ``capture``, ``can``, ``timed`` or ``raw``; ``device`` the
    registry name of a dump's decoder; ``chosen`` how it was chosen (``named``, or the guess's scores)."""

    path: Path
    kind: str
    device: str | None = None
    chosen: str = ""
    size: int = 0


def head(path: Path, n: int = HEAD) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror}") from None


def guess_device(data: bytes) -> tuple[str | None, dict[str, dict[str, int]]]:
    """The registry device whose decoder reads ``data`` with frames and no checksum errors (most frames
    wins; None when none does), and every decoder's statistics (the batch decoders': the streaming
    ones', counted without building the frames where they can)."""
    scores = {}
    for name, dev in registry.DEVICES.items():
        dec = dev.batch_decoder(OFFSET_BAUD)
        getattr(dec, "feed_columns", dec.feed)(data, 0.0)
        dec.finish()
        scores[name] = dec.stats.as_dict()
    fits = [n for n, s in scores.items() if s["frames"] and not s["checksum_errors"]]
    best = max(fits, key=lambda n: scores[n]["frames"], default=None)
    return best, scores


def classify(path: Path, device: str | None = None) -> Source:
    """What ``path`` is, and (for a dump) which decoder reads it. ``device`` names it (``--device``). A
    folder or a glob is a drive's parts, read as one capture."""
    if drive.is_drive(path):
        if device is not None:
            raise InputError(f"{path} is a drive's parts: --device names the decoder of a dump")
        return Source(Path(path), "capture", size=sum(p.stat().st_size for p in drive.parts(path)))
    try:
        size = path.stat().st_size
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror}") from None
    data = head(path)
    if device is not None:
        registry.get(device)  # an unknown name is one clear line
    if data.startswith(MAGIC):
        if device is not None:
            raise InputError(f"{path} is an MCAP capture: --device names the decoder of a dump")
        return Source(path, "capture", size=size)
    if is_can_log(path, data):
        return Source(path, "can", "can", "suffix", size)
    if looks_timed(data, cut=bool(data) and len(data) == HEAD):
        kind, guessed_from = "timed", sample(data)
    elif path.suffix.lower() == ".mcap":
        raise InputError(f"{path} is not an MCAP file (no MCAP magic at its start)")
    else:
        kind, guessed_from = "raw", data
    if device is not None:
        return Source(path, kind, device, "named", size)
    best, scores = guess_device(guessed_from)
    if best is None:
        tried = ", ".join(f"{n} {s['frames']} frames" for n, s in scores.items())
        raise InputError(f"{path}: unknown format, nothing decodes it: not an MCAP capture, a CAN log "
                         f"({', '.join(CAN_SUFFIXES)}), a timestamp,hex dump, or a dump any decoder reads "
                         f"({tried})")
    s = scores[best]
    return Source(path, kind, best, f"guessed from content: {s['frames']} frames, no checksum errors", size)
