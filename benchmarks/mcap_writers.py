"""MCAP writers side by side on a capture's own messages: navhil's record builder (mcap_records.py) against
the `mcap` package's pure-Python writer and foxglove-sdk's compiled one, microseconds a message.

    python benchmarks/mcap_writers.py [--minutes 10] [--scenario suburban] [--rounds 3]

The messages are those of a simulated drive (raw reads, /imu, /gps/fix, /compass/heading, truth), written in
their log-time order with chunks cut at a second of log time (`writer.ChunkedWriter`; foxglove-sdk's writer
by a `flush` whenever the next message would make its chunk span more), zstd and lz4. navhil's builder is
timed twice: the messages handed over in batches of 4096 (what `CaptureWriter` does) and one call a message.
Its output is compared with the `mcap` writer's byte for byte; foxglove-sdk's is read back with `mcap`'s
reader (it cannot store the publish times and sequences, and writes its schemas and channels only inside
chunks, so its file is not the same). CPU time (process_time), best of the rounds.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from functools import partial
from pathlib import Path

from mcap.reader import make_reader

from firmware_sim.streams import drive
from tools.capture.simulated import write_capture
from tools.capture.writer import CHUNK_SECONDS, ChunkedWriter

BATCH = 4096


def load(path: Path) -> tuple[dict, dict, list]:
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        schemas = {i: (s.name, s.encoding, s.data) for i, s in summary.schemas.items()}
        channels = {i: (c.topic, c.message_encoding, c.schema_id, dict(c.metadata))
                    for i, c in summary.channels.items()}
        msgs = [(m.channel_id, m.log_time, m.publish_time, m.data, m.sequence)
                for _, _, m in r.iter_messages(log_time_order=True)]
    return schemas, channels, msgs


def ours(path: Path, engine: str, compression: str, schemas: dict, channels: dict, msgs: list,
         batched: bool) -> None:
    with open(path, "wb") as f:
        w = ChunkedWriter(f, "bench", compression=compression, engine=engine)
        sid = {i: w.schema(*s) for i, s in schemas.items()}
        cid = {i: w.channel(t, e, sid.get(s, 0), m) for i, (t, e, s, m) in channels.items()}
        if batched:
            rows = [(cid[c], lt, pt, d, q) for c, lt, pt, d, q in msgs]
            for i in range(0, len(rows), BATCH):
                w.messages(rows[i:i + BATCH])
        else:
            for c, lt, pt, d, q in msgs:
                w.message(cid[c], lt, pt, d, q)
        w.finish()


def foxglove_sdk(path: Path, compression: str, schemas: dict, channels: dict, msgs: list) -> None:
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    ctx = foxglove.Context()
    kind = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4}[compression]
    w = foxglove.open_mcap(path, allow_overwrite=True, context=ctx,
                           writer_options=MCAPWriteOptions(compression=kind, compression_threads=0))
    chans = {}
    for i, (topic, enc, s, meta) in channels.items():
        schema = None
        if s:
            schema = foxglove.Schema(name=schemas[s][0], encoding=schemas[s][1], data=schemas[s][2])
        # the raw channels have no schema and are not JSON: foxglove.Channel refuses them, the base does not
        chans[i] = ctx._create_channel(topic, message_encoding=enc, schema=schema, metadata=meta)
    span = round(CHUNK_SECONDS * 1e9)
    lo = hi = None
    for c, lt, _, d, _ in msgs:
        if lo is not None and max(hi, lt) - min(lo, lt) > span:
            w.flush()
            lo = None
        lo, hi = (lt, lt) if lo is None else (min(lo, lt), max(hi, lt))
        chans[c].log(d, log_time=lt)
    w.close()


def timed(fn, rounds: int) -> float:
    best = float("inf")
    for _ in range(rounds):
        start = time.process_time()
        fn()
        best = min(best, time.process_time() - start)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--scenario", default="suburban")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "source.mcap"
        write_capture(drive(args.scenario, seed=1, duration=args.minutes * 60.0), src)
        schemas, channels, msgs = load(src)
        n = len(msgs)
        size = sum(len(m[3]) for m in msgs)
        print(f"{n} messages ({size / n:.0f} bytes each on average) of {args.scenario}, "
              f"{args.minutes:g} min; CPU us a message, best of {args.rounds}")
        for comp in ("zstd", "lz4"):
            out = {k: Path(tmp) / f"{k}-{comp}.mcap" for k in ("navhil", "navhil1", "mcap", "foxglove")}
            data = (schemas, channels, msgs)
            runs = {"navhil": partial(ours, out["navhil"], "navhil", comp, *data, True),
                    "navhil1": partial(ours, out["navhil1"], "navhil", comp, *data, False),
                    "mcap": partial(ours, out["mcap"], "mcap", comp, *data, True),
                    "foxglove": partial(foxglove_sdk, out["foxglove"], comp, *data)}
            t = {k: timed(fn, args.rounds) for k, fn in runs.items()}
            same = out["navhil"].read_bytes() == out["mcap"].read_bytes() == out["navhil1"].read_bytes()
            with open(out["foxglove"], "rb") as f:
                back = sum(1 for _ in make_reader(f).iter_messages())
            us = {k: v / n * 1e6 for k, v in t.items()}
            print(f"{comp}: navhil {us['navhil']:.2f} (batches) / {us['navhil1']:.2f} (one call a message), "
                  f"mcap {us['mcap']:.2f}, foxglove-sdk {us['foxglove']:.2f}; "
                  f"mcap / navhil {us['mcap'] / us['navhil']:.1f}x, foxglove-sdk / navhil "
                  f"{us['foxglove'] / us['navhil']:.2f}x")
            print(f"  navhil's file {'is' if same else 'IS NOT'} byte-identical to mcap's "
                  f"({os.path.getsize(out['navhil'])} bytes); foxglove-sdk's: {back} of {n} messages "
                  f"read back, {os.path.getsize(out['foxglove'])} bytes")


if __name__ == "__main__":
    main()
