"""``navhil convert`` decodes raw dumps with the batch decoders: what it writes is what the streaming
decoders make of the same bytes (the same messages and times on the raw channels, the same frames, the
same decoder statistics), on a simulated drive's dumps as the devices sent them and damaged."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import pytest

from drivers import registry
from tools.capture.dumps.raw import OFFSET_BAUD, Retimer
from tools.capture.reader import Capture

ROOT = Path(__file__).resolve().parents[1]
DEVICES = ("imu440", "superstar2", "kvh")


def navhil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


def damage(data: bytes, rng: random.Random) -> bytes:
    """Bit flips, dropped bytes and bursts of garbage, about one every 2 kB."""
    d = bytearray(data)
    for _ in range(len(d) // 2000):
        p = rng.randrange(len(d))
        op = rng.random()
        if op < 0.4:
            d[p] ^= 1 << rng.randrange(8)
        elif op < 0.7:
            del d[p]
        else:
            d[p:p] = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 40)))
    return bytes(d)


@pytest.fixture(scope="module")
def dumps(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    where = tmp_path_factory.mktemp("dumps")
    sim = where / "sim.mcap"
    r = navhil("simulate", "suburban", "--duration", "60", "-o", str(sim))
    assert r.returncode == 0, r.stderr
    rng = random.Random(1)
    out = {}
    with Capture(sim) as c:
        for dev in DEVICES:
            data = b"".join(x for _, x in c.raw(dev))
            for name, body in ((dev, data), (f"{dev}-damaged", damage(data, rng))):
                out[name] = where / f"{name}.bin"
                out[name].write_bytes(body)
    return out


def streaming_retimer(device: str, utc_origin: float | None) -> Retimer:
    r = Retimer(device, registry.get(device).baud, utc_origin=utc_origin)
    r._decoder = registry.get(device).decoder(OFFSET_BAUD)  # the reference: the streaming decoder
    return r


@pytest.mark.parametrize("damaged", [False, True])
def test_convert_writes_what_the_streaming_decoders_make(dumps: dict[str, Path], tmp_path: Path,
                                                         damaged: bool) -> None:
    files = {dev: dumps[f"{dev}-damaged" if damaged else dev] for dev in DEVICES}
    out = tmp_path / "out.mcap"
    named = [a for dev, f in files.items() for a in ("--device", f"{dev}={f}")]
    r = navhil("convert", *named, "-o", str(out))
    assert r.returncode == 0, r.stderr
    info = json.loads(navhil("info", str(out), "--json").stdout)
    with Capture(out) as c:
        utc_origin = c.origin_ns / 1e9
        for dev, path in files.items():
            data = path.read_bytes()
            ref = streaming_retimer(dev, utc_origin if dev == "superstar2" else None)
            messages = []
            for k in range(0, len(data), 1 << 16):
                messages += ref.feed(data[k:k + (1 << 16)])
            messages += ref.finish()
            assert info["decoders"][dev] == ref.stats, dev
            got = [(round(t, 6), data) for t, data in c.raw(dev)]
            assert got == [(round(t, 6), data) for t, data, _ in messages], dev
            frames = sum(len(f) for _, _, f in messages)
            assert frames == ref.stats["frames"] == info["decoders"][dev]["frames"]
    if damaged:
        assert all(info["decoders"][dev]["resyncs"] > 0 for dev in DEVICES)


@pytest.mark.parametrize("device", DEVICES)
def test_retimer_batch_and_streaming_give_the_same_messages(dumps: dict[str, Path], device: str) -> None:
    """The retimer's messages (time, bytes, frames with their rebuilt times) and placement counts are
    the same with either decoder, fed in any pieces."""
    data = dumps[f"{device}-damaged"].read_bytes()
    utc_origin = 1.7e9 if device == "superstar2" else None
    rng = random.Random(device)
    for piece in (1 << 16, 4096, rng.randrange(100, 5000)):
        a = Retimer(device, registry.get(device).baud, utc_origin=utc_origin)
        b = streaming_retimer(device, utc_origin)
        got, want = [], []
        for k in range(0, len(data), piece):
            got += a.feed(data[k:k + piece])
            want += b.feed(data[k:k + piece])
        got += a.finish()
        want += b.finish()
        assert got == want
        assert a.stats == b.stats and a.placement == b.placement
