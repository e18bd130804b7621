"""Navigation solutions built in bulk (``CaptureWriter.solution_columns``, ``codecs.solution_payloads``)
against the same solutions built one by one (``solution`` then ``transform``, protobuf's own messages):
the same channels and the same bytes, over random solutions with the edge values a solution can carry
(the poles, the antimeridian, +0.0 and -0.0, NaN, infinities, unknown deviations). And the scalar ENU
position of the one-by-one path against numpy's ``fusion.earth`` steps, bit for bit."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.frames import SolutionFrame
from fusion.earth import ecef_to_enu_matrix, llh_to_ecef
from tools.capture.codecs import enu_position, enu_positions
from tools.capture.writer import FeedWriter

EDGES = [0.0, -0.0, math.pi / 2, -math.pi / 2, math.pi, -math.pi, math.nan, math.inf, -math.inf, 1e-300,
         -5e-324, 1e300]
ANGLE = st.one_of(st.sampled_from(EDGES), st.floats(-4.0, 4.0), st.floats(allow_nan=True))
HEIGHT = st.one_of(st.sampled_from(EDGES), st.floats(-1000.0, 20000.0), st.floats(allow_nan=True))
# an infinite attitude angle is no attitude (attitude.quaternion refuses it, one by one as in bulk)
ATTITUDE = st.one_of(st.sampled_from([a for a in EDGES if not math.isinf(a)]), st.floats(-4.0, 4.0),
                     st.floats(allow_nan=True, allow_infinity=False))
VALUE = st.one_of(st.sampled_from(EDGES), st.floats(-100.0, 100.0), st.floats(allow_nan=True))
STD = st.one_of(st.none(), st.sampled_from([0.0, math.nan, math.inf]), st.floats(0.0, 50.0))
SOLUTION = st.fixed_dictionaries({
    "t": st.floats(0.0, 1e6), "lat": ANGLE, "lon": ANGLE, "height": HEIGHT,
    "vel": st.tuples(VALUE, VALUE, VALUE), "roll": ATTITUDE, "pitch": ATTITUDE,
    "heading": ATTITUDE,
    "aiding": st.sampled_from(["none", "gps", "compass", "predicted", "", "gps+compass"]),
    "std": st.one_of(st.none(), st.tuples(STD, STD, STD))})
ORIGIN = st.one_of(st.none(), st.tuples(st.sampled_from([0.0, math.pi / 2, -math.pi / 2, 0.7]),
                                        st.sampled_from([0.0, math.pi, -math.pi, 2.1]),
                                        st.sampled_from([0.0, -30.0, 350.5])))


class Tap:
    """Every channel and message a writer gives its live view, in order."""

    def __init__(self) -> None:
        self.seen: list[tuple[Any, ...]] = []

    def channel(self, channel_id: int, topic: str, message_encoding: str, schema: Any, metadata: Any) -> None:
        self.seen.append(("channel", channel_id, topic, message_encoding, schema, dict(metadata)))

    def message(self, channel_id: int, log_time_ns: int, data: bytes) -> None:
        self.seen.append(("message", channel_id, log_time_ns, bytes(data)))


def _frames(rows: list[dict[str, Any]], device: str, kind: str) -> list[SolutionFrame]:
    return [SolutionFrame(device, kind, r["t"], r["lat"], r["lon"], r["height"], r["vel"], r["roll"],
                          r["pitch"], r["heading"], r["aiding"],
                          None if r["std"] is None else r["std"]) for r in rows]


def _std_column(rows: list[dict[str, Any]]) -> np.ndarray | None:
    if all(r["std"] is None for r in rows):
        return None
    return np.array([[math.nan] * 3 if r["std"] is None else [math.nan if v is None else v for v in r["std"]]
                     for r in rows], np.float64).reshape(len(rows), 3)


def _one_by_one(batches: list[tuple[str, str, list[dict[str, Any]]]], origin: Any) -> list[tuple[Any, ...]]:
    tap = Tap()
    w = FeedWriter(tap, origin_ns=1_700_000_000 * 10**9, enu_origin=origin)
    with np.errstate(all="ignore"):  # numpy's warnings of NaN and infinite positions, one by one
        for device, kind, rows in batches:
            for s in _frames(rows, device, kind):
                w.solution(s)
                w.transform(s)
    return tap.seen


def _bulk(batches: list[tuple[str, str, list[dict[str, Any]]]], origin: Any) -> list[tuple[Any, ...]]:
    tap = Tap()
    w = FeedWriter(tap, origin_ns=1_700_000_000 * 10**9, enu_origin=origin)
    for device, kind, rows in batches:
        c = {name: np.array([r[name] for r in rows], np.float64)
             for name in ("t", "lat", "lon", "height", "vel", "roll", "pitch", "heading")}
        w.solution_columns(device, kind, c["t"], c["lat"], c["lon"], c["height"],
                           c["vel"].reshape(len(rows), 3), c["roll"], c["pitch"], c["heading"],
                           [r["aiding"] for r in rows], _std_column(rows))
    return tap.seen


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(truth=st.lists(SOLUTION, max_size=12), nav=st.lists(SOLUTION, max_size=12), origin=ORIGIN,
       kind=st.sampled_from(["kf", "ukf", ""]))
def test_property_solutions_in_bulk_are_the_one_by_one_messages(truth: list[dict[str, Any]],
                                                                nav: list[dict[str, Any]], origin: Any,
                                                                kind: str) -> None:
    # the NaN in the std may also come as None in a frame: the bulk columns say it with NaN
    batches = [("truth", "truth", truth), ("navhil", kind, nav)]
    expected = _one_by_one(batches, origin)
    assert _bulk(batches, origin) == expected
    assert sum(e[0] == "message" for e in expected) == 3 * (len(truth) + len(nav))


def test_solutions_in_bulk_across_many_rows_and_calls() -> None:
    """Rows enough that the bulk positions leave every shape of small input behind, a second call on
    channels that exist already, and a drive around a pole and over the antimeridian."""
    rng = np.random.default_rng(7)
    n = 3000
    rows = [{"t": 0.1 * i, "lat": float(rng.uniform(-math.pi / 2, math.pi / 2)),
             "lon": float(rng.uniform(-math.pi, math.pi)), "height": float(rng.uniform(-50, 3000)),
             "vel": tuple(rng.normal(0, 10, 3).tolist()), "roll": float(rng.normal(0, 0.1)),
             "pitch": float(rng.normal(0, 0.1)), "heading": float(rng.uniform(0, 2 * math.pi)),
             "aiding": ["gps", "none"][i % 2],
             "std": tuple(rng.uniform(0.1, 5, 3).tolist()) if i % 3 else None}
            for i in range(n)]
    polar = [dict(r, lat=math.pi / 2 - 1e-9 * i, lon=math.pi - 1e-7 * i if i % 2 else -math.pi + 1e-7 * i)
             for i, r in enumerate(rows[:200])]
    batches = [("truth", "truth", rows[:1700]), ("truth", "truth", rows[1700:]), ("navhil", "kf", polar)]
    assert _bulk(batches, None) == _one_by_one(batches, None)


def _numpy_enu(lat: float, lon: float, height: float, origin: tuple[float, float, float]) -> bytes:
    """The ENU position by ``fusion.earth``'s numpy steps, as bytes."""
    ecef0 = llh_to_ecef(*origin)
    to_enu = ecef_to_enu_matrix(origin[0], origin[1]).T
    with np.errstate(all="ignore"):
        ecef = np.asarray(llh_to_ecef(lat, lon, height), dtype=float)
        return ((ecef - ecef0) @ to_enu).reshape(3).tobytes()


@settings(max_examples=300, deadline=None)
@given(lat=ANGLE, lon=ANGLE, height=HEIGHT, origin=ORIGIN)
def test_property_scalar_enu_position_is_numpy_bit_for_bit(lat: float, lon: float, height: float,
                                                           origin: Any) -> None:
    origin = origin or (0.7, 2.1, 350.5)
    with np.errstate(all="ignore"):
        got = np.array(enu_position(lat, lon, height, origin)).tobytes()
    assert got == _numpy_enu(lat, lon, height, origin)


def test_scalar_enu_position_over_the_globe_is_numpy_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    origin = (0.61, -1.9, 120.0)
    lat = rng.uniform(-math.pi / 2, math.pi / 2, 20000)
    lon = rng.uniform(-math.pi, math.pi, 20000)
    height = rng.uniform(-400, 9000, 20000)
    bulk = enu_positions(lat, lon, height, origin)
    for i in range(len(lat)):
        expected = _numpy_enu(float(lat[i]), float(lon[i]), float(height[i]), origin)
        one = enu_position(float(lat[i]), float(lon[i]), float(height[i]), origin)
        assert np.array(one).tobytes() == expected
        assert bulk[i].tobytes() == expected
