"""navhil's MCAP record builder (tools/capture/mcap_records.py) writes what the ``mcap`` package's writer
writes for the same calls, byte for byte: on the real commands (``simulate``, ``convert`` of raw dumps and
of a split drive's parts, ``recover``) run once with each (``NAVHIL_MCAP_WRITER``), and on random calls of
every kind (out-of-order times, messages larger than a chunk, metadata between messages, flushes, the
three compressions). Its files open in ``mcap``'s reader with every CRC checked; the IMU samples
serialised without protobuf messages are protobuf's own bytes."""

from __future__ import annotations

import io
import os
import subprocess

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from drivers.frames import ImuFrame
from tests.test_convert import make_dumps
from tests.test_logger import NAVHIL, ROOT
from tests.test_split_readers import CUT, _split
from tools.capture.codecs import imu_bytes, imu_message
from tools.capture.mcap_records import McapPackageRecords, RecordWriter
from tools.capture.reader import Capture


def _run(engine: str, *argv) -> subprocess.CompletedProcess:
    r = subprocess.run([*NAVHIL, *map(str, argv)], cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "NAVHIL_MCAP_WRITER": engine})
    assert r.returncode == 0, r.stderr
    return r


def _both(tmp_path, name: str, *argv) -> tuple[bytes, bytes]:
    """The command's output written by each engine (``-o`` added)."""
    out = {}
    for engine in ("navhil", "mcap"):
        path = tmp_path / f"{name}-{engine}.mcap"
        _run(engine, *argv, "-o", path)
        out[engine] = path.read_bytes()
    return out["navhil"], out["mcap"]


def _opens_everywhere(data: bytes) -> int:
    """Messages that mcap's reader (summary, then a walk checking every chunk's CRC) and navhil's own
    reader find in the file; they must agree."""
    by_summary = sum(1 for _ in make_reader(io.BytesIO(data)).iter_messages())
    walked = sum(1 for r in StreamReader(io.BytesIO(data), validate_crcs=True).records
                 if type(r).__name__ == "Message")
    assert by_summary == walked
    return by_summary


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim")
    return tmp, _both(tmp, "sim", "simulate", "suburban", "--duration", "90")


def test_simulate_writes_the_same_bytes_as_mcaps_writer(simulated):
    tmp, (ours, theirs) = simulated
    assert ours == theirs
    assert _opens_everywhere(ours) > 10_000
    with Capture(tmp / "sim-navhil.mcap") as c:
        assert c.complete and sum(1 for _ in c.frames()) > 9000


def test_convert_of_raw_dumps_writes_the_same_bytes_as_mcaps_writer(tmp_path):
    paths = make_dumps(tmp_path / "dumps", seconds=30)
    ours, theirs = _both(tmp_path, "conv", "convert", *paths.values())
    assert ours == theirs
    assert _opens_everywhere(ours) == 2 * (3000 + 30 + 300) + 6  # each read, its frame, 2 lines a device


def test_a_split_drive_converted_and_its_part_recovered_are_the_same_bytes(simulated, tmp_path):
    tmp, _ = simulated
    folder = tmp_path / "parts"
    folder.mkdir()
    parts = _split(tmp / "sim-navhil.mcap", folder, CUT)
    ours, theirs = _both(tmp_path, "drive", "convert", folder)
    assert ours == theirs and _opens_everywhere(ours) > 10_000
    # a part cut short, as a killed logger leaves it, recovered by each engine
    cut = tmp_path / "cut.mcap.part"
    data = parts[1].read_bytes()
    cut.write_bytes(data[:len(data) * 2 // 3])
    ours, theirs = _both(tmp_path, "rec", "recover", cut)
    assert ours == theirs and _opens_everywhere(ours) > 1000


_name = st.text(st.characters(codec="utf-8"), max_size=6)
_meta = st.dictionaries(_name, _name, max_size=3)
_time = st.integers(0, 5 * 10**9) | st.integers(0, 2**64 - 1)
_op = st.one_of(
    st.tuples(st.just("schema"), _name, st.sampled_from(["protobuf", "jsonschema"]), st.binary(max_size=40)),
    st.tuples(st.just("channel"), _name, st.sampled_from(["json", "application/octet-stream"]), _meta),
    st.tuples(st.just("messages"),
              st.lists(st.tuples(st.integers(0, 5), _time, _time, st.binary(max_size=300),
                                 st.integers(0, 2**32 - 1)), max_size=30),
              st.sampled_from([None, 10**9, 3])),
    st.tuples(st.just("metadata"), _name, _meta),
    st.tuples(st.just("flush")),
    st.tuples(st.just("raw"), st.binary(max_size=20)),
)


def _replay(cls, compression: str, chunk_size: int, ops) -> bytes:
    f = io.BytesIO()
    w = cls(f, chunk_size, compression)
    w.start(library="test")
    channels = 0
    for op in ops:
        if op[0] == "schema":
            w.register_schema(op[1], op[2], op[3])
        elif op[0] == "channel":
            channels = w.register_channel(op[1], op[2], 0, op[3])
        elif op[0] == "messages" and channels:
            w.add_messages([(1 + c % channels, lt, pt, d, q) for c, lt, pt, d, q in op[1]], op[2])
        elif op[0] == "metadata":
            w.add_metadata(op[1], op[2])
        elif op[0] == "flush":
            w.flush()
        elif op[0] == "raw":
            w.write_raw(op[1])
    w.finish()
    return f.getvalue()


@settings(max_examples=150, deadline=None)
@given(ops=st.lists(_op, max_size=25), compression=st.sampled_from(["zstd", "lz4", ""]),
       chunk_size=st.sampled_from([1 << 20, 500, 1]))
def test_random_calls_give_mcaps_bytes(ops, compression, chunk_size):
    ours = _replay(RecordWriter, compression, chunk_size, ops)
    assert ours == _replay(McapPackageRecords, compression, chunk_size, ops)
    if not any(op[0] == "raw" and op[1] for op in ops):  # stray bytes between records are no MCAP
        _opens_everywhere(ours)


_double = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, -0.0, 5e-324])
_vec = st.tuples(_double, _double, _double)


@settings(max_examples=400, deadline=None)
@given(accel=_vec | st.sampled_from([(1.0, 2.0, 3.0)]), gyro=_vec | st.sampled_from([(0.5, -0.5, 0.25)]),
       temperature=st.none() | _double, status=st.integers(0, 2**32 - 1),
       seq=st.none() | st.integers(-(2**63), 2**63 - 1), t_dev=st.none() | _double,
       device=st.sampled_from(["imu440", "j1939:0x80", "", "é"]), kind=st.sampled_from(["S1", "", "ARI"]),
       t_ns=st.integers(0, 2**62))
def test_imu_samples_serialised_directly_are_protobufs_bytes(accel, gyro, temperature, status, seq, t_dev,
                                                             device, kind, t_ns):
    f = ImuFrame(device, kind, 0.0, accel, gyro, temperature=temperature, status=status, seq=seq, t_dev=t_dev)
    assert imu_bytes(f, t_ns) == imu_message(f, t_ns).SerializeToString()
