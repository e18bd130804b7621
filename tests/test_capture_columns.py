"""convert's whole-dump path works on columns (times and fields in arrays, no frame objects) and writes
what the per-frame path writes, byte for byte: the retimer's kernel gives the messages of the per-frame
placement rules (written out below as the reference), a capture written from its columns is the same
file as one written message by message through ``CaptureWriter.decoded``, and the IMU samples and
headings serialised in bulk are protobuf's own bytes, one row or many."""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import imu440, registry
from drivers.clock import counter_step
from drivers.frames import NO_FIX, Frame, GpsFrame, HeadingFrame, ImuFrame
from tests.test_batch_decode_convert import damage
from tools.capture.codecs import (
    gps_column_payloads,
    gps_message,
    gps_payloads,
    heading_bytes,
    heading_message,
    heading_payloads,
    imu_bytes,
    imu_message,
    imu_payloads,
)
from tools.capture.dumps.raw import Retimer, _stamp
from tools.capture.writer import CaptureWriter

DEVICES = ("imu440", "superstar2", "kvh")
FAST = {"imu440": 1000.0, "kvh": 30.0}  # Hz: more frames than the line carries at the baud


class PerFrameRetimer(Retimer):
    """The placement rules one frame at a time (``_place``, ``_tag``, ``_boundary``), as plain Python:
    the reference the kernel is held to."""

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self._by_baud_only = self.timing is None
        self._headings, self._first_heading = 0, 0.0
        self._buf, self._base, self._fed = bytearray(), 0, 0
        self._pending: list[tuple[int, Frame]] = []
        self._cur: tuple[int, float, list[Frame]] | None = None
        self._last: tuple[int, float] | None = None
        self._seg: tuple[float, int] | None = None
        self._count, self._seq, self._last_utc = 0, None, None

    def feed(self, data: bytes) -> list[tuple[float, bytes, list[Frame]]]:
        frames = self._decoder.feed(data, float(self._fed))
        self._fed += len(data)
        self._buf += data
        return self._place(frames)

    def finish(self) -> list[tuple[float, bytes, list[Frame]]]:
        out = self._place(self._decoder.finish())
        if self._pending:
            self.placement.method += "; no time tag found: every frame by byte offset"
            self._last = (0, self.t_start)
            pending, self._pending = self._pending, []
            for o, f in pending:
                out += self._boundary(o, self._from_last(o), f)
        if self._cur is not None:
            o, t, frames = self._cur
            out.append((t, bytes(self._buf[o - self._base:]), frames))
        elif self._buf:
            out.append((self.t_start, bytes(self._buf), []))
        return out

    def _place(self, frames: list[Frame]) -> list[tuple[float, bytes, list[Frame]]]:
        out: list[tuple[float, bytes, list[Frame]]] = []
        for f in frames:
            o = round(f.t)
            self.placement.frames += 1
            tag = self._tag(o, f)
            if tag is None and self._last is None and not self._by_baud_only:
                self._pending.append((o, f))
                continue
            if tag is not None:
                self.placement.tagged += 1
                pending, self._pending = self._pending, []
                for po, pf in pending:
                    out += self._boundary(po, tag - (o - po) * self.byte_time, pf)
                t = tag
            elif self._by_baud_only:
                t = self.t_start + o * self.byte_time
            else:
                t = self._from_last(o)
            out += self._boundary(o, t, f)
        return out

    def _from_last(self, o: int) -> float:
        lo, lt = self._last  # type: ignore[misc]
        return lt + (o - lo) * self.byte_time

    def _tag(self, o: int, f: Frame) -> float | None:
        timing, seq = self.timing, getattr(f, "seq", None)
        if isinstance(timing, registry.ByCounter) and isinstance(seq, int):
            step = None if self._seq is None else counter_step(self._seq, seq, timing.modulus)
            if step is None:
                if self._seq is not None:
                    self.placement.counter_resets += 1
                t0 = self.t_start + o * self.byte_time if self._last is None else self._from_last(o)
                self._seg, self._count = (t0, 0), 0
            else:
                self._count += step
            self._seq = seq
            return self._seg[0] + self._count / self.rate  # type: ignore[index,operator]
        if isinstance(timing, registry.ByUtc) and self.utc_origin is not None and isinstance(f, GpsFrame):
            utc = f.utc
            if utc is None and f.tod is not None and self._last_utc is not None:
                last = self._last_utc
                day = math.floor(last / 86400.0) * 86400.0
                utc = min((day + k * 86400.0 + f.tod for k in (-1, 0, 1)), key=lambda u: abs(u - last))
            if utc is not None:
                self._last_utc = utc
                return utc - self.utc_origin
        if isinstance(timing, registry.ByRate) and self.rate and isinstance(f, self._frame):
            if not self._headings:
                self._first_heading = self.t_start + o * self.byte_time
            self._headings += 1
            return self._first_heading + (self._headings - 1) / self.rate
        return None

    def _boundary(self, o: int, t: float, f: Frame) -> list[tuple[float, bytes, list[Frame]]]:
        out = []
        if self._cur is None:
            if o > self._base:
                out.append((t - (o - self._base) * self.byte_time, bytes(self._buf[:o - self._base]), []))
        else:
            co, ct, cframes = self._cur
            if o == co:
                cframes.append(_stamp(f, ct))
                return out
            earliest = ct + (o - co) * self.byte_time
            if t < earliest - 1e-9:
                self.placement.clamped += 1
                t = earliest
            out.append((ct, bytes(self._buf[co - self._base:o - self._base]), cframes))
        del self._buf[:o - self._base]
        self._base = o
        self._cur = (o, t, [_stamp(f, t)])
        self._last = (o, t)
        return out


@pytest.fixture(scope="module")
def dumps() -> dict[str, bytes]:
    """The three devices' dumps of a simulated drive, and each damaged, restarted and headless."""
    from firmware_sim.streams import drive

    streams = drive("suburban", seed=2, duration=120.0).streams
    rng = random.Random(7)
    out = {}
    for dev in DEVICES:
        data = b"".join(x for _, x in streams[dev])
        half = len(data) // 2
        out[dev] = data
        out[f"{dev}-damaged"] = damage(data, rng)
        out[f"{dev}-restarted"] = data[:half] + data[:half // 2]  # the IMU's counter runs again from 0
        out[f"{dev}-headless"] = bytes(range(256)) + data[len(data) // 3:]  # a cut first message, junk first
    return out


def _fed(r: Retimer, data: bytes, piece: int) -> list[tuple[float, bytes, list[Frame]]]:
    out = []
    for k in range(0, len(data), piece):
        out += r.feed(data[k:k + piece])
    return out + r.finish()


@pytest.mark.parametrize("variant", ["", "-damaged", "-restarted", "-headless"])
@pytest.mark.parametrize("device", DEVICES)
def test_the_kernel_places_frames_as_the_per_frame_rules_do(dumps: dict[str, bytes], device: str,
                                                           variant: str) -> None:
    data = dumps[device + variant]
    baud = registry.get(device).baud
    # a rate faster than the line can carry the frames: most times are raised to the line's pace
    options = [{}, {"utc_origin": 1.7e9}] if device == "superstar2" else [{}, {"rate": FAST[device]}]
    for kw in options:
        for piece in (1 << 16, 997, len(data) + 1):
            got_r, want_r = Retimer(device, baud, **kw), PerFrameRetimer(device, baud, **kw)
            got, want = _fed(got_r, data, piece), _fed(want_r, data, piece)
            assert got == want, (device, variant, kw, piece)
            assert got_r.placement == want_r.placement and got_r.stats == want_r.stats
            if "rate" in kw:
                assert got_r.placement.clamped > len(got) // 2


@pytest.mark.parametrize("seed", [1, 2])
def test_gps_columns_are_placed_as_the_frames(seed: int) -> None:
    """The Superstar II's mixed port (#20, GGA with a time of day only, RMC with a date, and GSA, #23
    and #33 that the streaming reader decodes), damaged and cut: the UTC and time of day the retimer
    reads from the columns place every message where the per-frame rules place it."""
    from tests.test_superstar2 import _mixed_stream

    rng = random.Random(seed)
    data = damage(b"".join(_mixed_stream(rng, 300)), rng)
    data = data[len(data) // 7:]  # a GGA first, dated only by a later fix
    for kw in ({}, {"utc_origin": 1.7e9}):
        for piece in (1 << 16, 997):
            got_r, want_r = Retimer("superstar2", 19200, **kw), PerFrameRetimer("superstar2", 19200, **kw)
            got, want = _fed(got_r, data, piece), _fed(want_r, data, piece)
            assert got == want and got_r.placement == want_r.placement and got_r.stats == want_r.stats
            if kw:
                assert got_r.placement.tagged > 600


def _s0(k: int) -> bytes:
    """An S0 packet: no counter, so no time tag for the IMU-440's dump timing."""
    return imu440.encode(ImuFrame("imu440", "S0", None, (0.01 * k, 0.2, -9.8), (0.01, 0.002, 0.03),
                                  temperature=25.0, rate_temperature=(25.0, 25.0, 25.0), mag=(0.1, 0.2, 0.3),
                                  t_dev=0.01 * k))


@pytest.mark.parametrize("tagged_after", [None, 300])
def test_frames_before_any_time_tag_wait_across_feeds(dumps: dict[str, bytes], tagged_after: int | None
                                                      ) -> None:
    """Untagged frames wait for the first tag over many feeds and are placed back from it at the baud;
    with no tag at all they go by byte offset at the end, as the per-frame rules do."""
    data = b"".join(_s0(k) for k in range(400))
    if tagged_after is not None:
        data = data[:tagged_after * len(_s0(0))] + dumps["imu440"][:20000]
    got_r, want_r = Retimer("imu440", 115200), PerFrameRetimer("imu440", 115200)
    got, want = _fed(got_r, data, 500), _fed(want_r, data, 500)
    assert got == want and got_r.placement == want_r.placement
    assert ("no time tag found" in got_r.placement.method) == (tagged_after is None)


@pytest.mark.parametrize("variant", ["", "-damaged", "-restarted"])
def test_a_capture_from_columns_is_the_file_message_by_message(dumps: dict[str, bytes], tmp_path: Path,
                                                              variant: str) -> None:
    paths = []
    for how in ("columns", "messages"):
        path = tmp_path / f"{how}.mcap"
        with CaptureWriter(path, {"source": "test"}, origin_ns=1_700_000_000_000_000_000) as w:
            for dev in DEVICES:
                data = dumps[dev + variant]
                baud = registry.get(dev).baud
                if how == "columns":
                    r = Retimer(dev, baud, utc_origin=1.7e9)
                    for k in range(0, len(data), 1 << 20):
                        w.decoded_columns(dev, r.feed_columns(data[k:k + (1 << 20)]))
                    w.decoded_columns(dev, r.finish_columns())
                else:
                    reference = PerFrameRetimer(dev, baud, utc_origin=1.7e9)
                    for t, body, frames in _fed(reference, data, 1 << 16):
                        w.decoded(dev, t, body, frames)
        paths.append(path)
    assert paths[0].read_bytes() == paths[1].read_bytes()


_double = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, -0.0, 5e-324])
_opt = st.none() | _double


@settings(max_examples=150, deadline=None)
@given(rows=st.lists(st.tuples(st.tuples(_double, _double, _double), st.tuples(_double, _double, _double),
                               _opt, st.integers(0, 2**32 - 1), st.none() | st.integers(-(2**63), 2**63 - 1),
                               _opt, st.integers(0, 2**62)), min_size=1, max_size=8),
       device=st.sampled_from(["imu440", "", "é" * 70]), kind=st.sampled_from(["S1", ""]))
def test_imu_samples_in_bulk_are_protobufs_bytes(rows: list[tuple], device: str, kind: str) -> None:
    frames = [ImuFrame(device, kind, 0.0, a, g, temperature=tp, status=s, seq=q, t_dev=td)
              for a, g, tp, s, q, td, _ in rows]
    t_ns = np.array([r[-1] for r in rows], np.int64)
    want = [imu_message(f, int(t)).SerializeToString() for f, t in zip(frames, t_ns.tolist(), strict=True)]
    assert [imu_bytes(f, int(t)) for f, t in zip(frames, t_ns.tolist(), strict=True)] == want
    blob, ends = imu_payloads(t_ns, device, kind, [f.accel for f in frames], [f.gyro for f in frames],
                              [f.temperature for f in frames], [f.status for f in frames],
                              [f.seq for f in frames], [f.t_dev for f in frames])
    starts = [0, *ends[:-1].tolist()]
    assert [blob[a:b].tobytes() for a, b in zip(starts, ends.tolist(), strict=True)] == want


@settings(max_examples=150, deadline=None)
@given(rows=st.lists(st.tuples(_double, st.booleans(), _opt, _opt, st.integers(0, 2**62)), min_size=1,
                     max_size=8),
       device=st.sampled_from(["kvh", "", "é" * 70]), kind=st.sampled_from(["HDM", "HDG", ""]))
def test_headings_in_bulk_are_protobufs_bytes(rows: list[tuple], device: str, kind: str) -> None:
    frames = [HeadingFrame(device, kind, 0.0, h, true=tr, deviation=dv, variation=vr)
              for h, tr, dv, vr, _ in rows]
    t_ns = np.array([r[-1] for r in rows], np.int64)
    want = [heading_message(f, int(t)).SerializeToString()
            for f, t in zip(frames, t_ns.tolist(), strict=True)]
    assert [heading_bytes(f, int(t)) for f, t in zip(frames, t_ns.tolist(), strict=True)] == want
    blob, ends = heading_payloads(t_ns, device, kind, [f.heading for f in frames], [f.true for f in frames],
                                  [f.deviation for f in frames], [f.variation for f in frames])
    starts = [0, *ends[:-1].tolist()]
    assert [blob[a:b].tobytes() for a, b in zip(starts, ends.tolist(), strict=True)] == want



_vec3 = st.none() | st.tuples(_double, _double, _double)
_modes = st.sampled_from(["3d", "2d", "dgps-3d", "dead-reckoning", "base", ""])


def _bulk(t_ns: np.ndarray, device: str, frames: list[GpsFrame]) -> tuple[np.ndarray, np.ndarray]:
    return gps_payloads(t_ns, device, [f.lat for f in frames], [f.lon for f in frames],
                        [f.mode for f in frames], [f.height for f in frames], [f.hfom for f in frames],
                        [f.vfom for f in frames], [f.vel_enu for f in frames], [f.track for f in frames],
                        [f.sats for f in frames])


@settings(max_examples=200, deadline=None)
@given(rows=st.lists(st.tuples(_double, _double, _opt, _opt, _opt, _vec3, _opt,
                               st.none() | st.integers(0, 10**6), _modes, st.integers(0, 2**62)),
                     min_size=1, max_size=8),
       device=st.sampled_from(["superstar2", "", "é" * 70]))
def test_fixes_in_bulk_are_protobufs_bytes(rows: list[tuple], device: str) -> None:
    """``gps_payloads`` gives ``gps_message``'s bytes for fixes with any field unset, NaN, infinite,
    -0.0 or huge (a covariance that does not square to a finite number is left out, as one by one)."""
    frames = [GpsFrame(device, "ss2-20", 0.0, lat=la, lon=lo, height=h, hfom=hf, vfom=vf, vel_enu=v, track=tr,
                       sats=sv, mode=m) for la, lo, h, hf, vf, v, tr, sv, m, _ in rows]
    t_ns = np.array([r[-1] for r in rows], np.int64)
    try:
        want = [gps_message(f, int(t)).SerializeToString()
                for f, t in zip(frames, t_ns.tolist(), strict=True)]
    except OverflowError:  # a figure of merit whose square is no double: an error both ways
        with pytest.raises(OverflowError):
            _bulk(t_ns, device, frames)
        return
    blob, ends = _bulk(t_ns, device, frames)
    starts = [0, *ends[:-1].tolist()]
    assert [blob[a:b].tobytes() for a, b in zip(starts, ends.tolist(), strict=True)] == want


@pytest.mark.parametrize("variant", ["", "-damaged", "-headless"])
def test_gps_groups_in_bulk_are_the_frames_bytes(dumps: dict[str, bytes], variant: str) -> None:
    """The Superstar II's columns (#20, GGA, RMC) as ``/gps/fix`` bytes: the fixes are the frames that
    ``CaptureWriter.frame`` puts on ``/gps/fix``, and their bytes ``gps_message``'s."""
    from tests.test_superstar2 import _mixed_stream

    data = dumps["superstar2" + variant] + b"".join(_mixed_stream(random.Random(4), 200))
    dec = registry.get("superstar2").batch_decoder()
    cols = dec.feed_columns(data, 1000.0)
    assert {g.kind for g in cols.groups} == {"ss2-20", "GGA", "RMC"}
    for g, grp in enumerate(cols.groups):
        sel = np.flatnonzero(cols.group == g)
        t = np.empty(grp.n)
        t[cols.row[sel]] = cols.t[sel]  # the first-byte time of each row of the group
        frames = grp.frames(np.arange(grp.n), t.tolist())
        t_ns = np.rint(t * 1e9).astype(np.int64) + 1_700_000_000_000_000_000
        fix, blob, ends = gps_column_payloads(t_ns, grp.device, grp.columns, grp.unset)
        is_fix = [f.lat is not None and f.lon is not None and f.mode not in NO_FIX for f in frames]
        assert fix.tolist() == is_fix and any(is_fix)
        want = [gps_message(f, int(ns)).SerializeToString()
                for f, ns, ok in zip(frames, t_ns.tolist(), is_fix, strict=True) if ok]
        starts = [0, *ends[:-1].tolist()]
        assert [blob[a:b].tobytes() for a, b in zip(starts, ends.tolist(), strict=True)] == want
