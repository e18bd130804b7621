"""Reading a capture's messages in log-time order: navhil's damage-tolerant reader against the ``mcap``
package's own reader on the same file, run side by side, and what the one-second chunks cost in size.

    python benchmarks/capture_read.py [--minutes 15] [--repeat 3]

The capture is ``navhil simulate suburban --seed 1`` for the given minutes, written by navhil's writer
(chunks of at most a second of log time). Both readers go over every message of every topic in log-time
order, CRCs checked (``mcap``: ``validate_crcs=True``), and must give the same messages in the same
order. Printed: best time of each, their ratio, and the file's size beside the size the same messages
take in ``mcap``'s default chunks (1 MiB, what navhil wrote before).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from firmware_sim.streams import drive
from tools.capture.mcap_scan import McapFile
from tools.capture.simulated import write_capture


def ours(path: Path) -> list[tuple[int, int]]:
    mf = McapFile(path)
    try:
        topics = [ch.topic for ch in mf.channels.values()]
        return [(m.log_time, len(m.data)) for _, m in mf.messages(topics)]
    finally:
        mf.close()


def theirs(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        return [(m.log_time, len(m.data)) for _, _, m in reader.iter_messages(log_time_order=True)]


def one_mib_chunks(src: Path, dst: Path) -> None:
    """The same schemas, channels, messages and metadata in ``mcap``'s default chunking."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        w = Writer(out, compression=CompressionType.ZSTD)
        w.start()
        summary = reader.get_summary()
        sids = {k: w.register_schema(s.name, s.encoding, s.data) for k, s in summary.schemas.items()}
        cids = {k: w.register_channel(c.topic, c.message_encoding, sids.get(c.schema_id, 0), c.metadata)
                for k, c in summary.channels.items()}
        for _, ch, m in reader.iter_messages(log_time_order=False):
            w.add_message(cids[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
        for md in reader.iter_metadata():
            w.add_metadata(md.name, md.metadata)
        w.finish()


def best(fn, path: Path, repeat: int) -> tuple[float, list]:
    times, out = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(path)
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=15.0)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "drive.mcap"
        write_capture(drive("suburban", seed=1, duration=args.minutes * 60), path)
        t_ours, a = best(ours, path, args.repeat)
        t_theirs, b = best(theirs, path, args.repeat)
        if a != b:
            raise SystemExit("the two readers disagree")
        old = Path(tmp) / "one-mib.mcap"
        one_mib_chunks(path, old)
        print(f"{args.minutes:g} min capture, {len(a)} messages, best of {args.repeat}")
        print(f"  navhil reader  {t_ours:7.2f} s")
        print(f"  mcap reader    {t_theirs:7.2f} s   (navhil / mcap = {t_ours / t_theirs:.2f})")
        size, size_old = path.stat().st_size, old.stat().st_size
        print(f"  size with 1 s chunks {size / 1e6:.1f} MB, with 1 MiB chunks {size_old / 1e6:.1f} MB "
              f"({size / size_old:.2f}x)")


if __name__ == "__main__":
    main()
