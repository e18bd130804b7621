"""Every command that reads a capture takes a split drive's parts as one drive and gives what it gives
for the same drive in one file: a simulated drive cut into two parts at a time that falls inside packets
is evaluated, exported and described exactly as the whole."""

from __future__ import annotations

import json
import subprocess

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from tests.test_logger import NAVHIL, ROOT

CUT = 47.003  # s into the drive: inside an IMU packet's bytes at 100 Hz


def _split(whole, folder, cut_s: float) -> list:
    """``whole`` rewritten as two parts of one run, each message in the part of its log time."""
    with open(whole, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        origin = json.loads(meta["navhil"]["origin_ns"])
        cut_ns = origin + round(cut_s * 1e9)
        msgs = list(reader.iter_messages(log_time_order=False))
    # the last IMU read before the cut is cut too, 13 bytes into its packet: the rest goes into the next
    # part, stamped when its first byte came on the line, as the logger's next read would be
    k = max(i for i, (_, ch, m) in enumerate(msgs) if ch.topic == "/imu440/raw" and m.log_time < cut_ns)
    schema, channel, m = msgs[k]
    cut_ns = m.log_time + round(13 * 10 / 115200 * 1e9)
    head = m._replace(data=m.data[:13]) if hasattr(m, "_replace") else type(m)(
        channel_id=m.channel_id, sequence=m.sequence, log_time=m.log_time, publish_time=m.publish_time,
        data=m.data[:13])
    rest = type(m)(channel_id=m.channel_id, sequence=m.sequence, log_time=cut_ns, publish_time=cut_ns,
                   data=m.data[13:])
    msgs[k:k + 1] = [(schema, channel, head), (schema, channel, rest)]
    run = "drive-20260101T000000"
    paths = [folder / f"{run}-{k:03d}.mcap" for k in (0, 1)]
    for k, path in enumerate(paths):
        with open(path, "wb") as out:
            w = Writer(out)
            w.start()
            navhil = dict(meta["navhil"])
            navhil["part"] = json.dumps({"run": run, "index": k, "previous": paths[0].name if k else None})
            w.add_metadata("navhil", navhil)
            schemas, channels = {}, {}
            for schema, channel, m in msgs:
                if (m.log_time < cut_ns) != (k == 0):
                    continue
                if schema is not None and schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
                if channel.id not in channels:
                    channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                              schemas.get(channel.schema_id, 0),
                                                              dict(channel.metadata))
                w.add_message(channels[channel.id], m.log_time, m.data, m.publish_time, m.sequence)
            w.finish()
    return paths


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("drive")
    whole = tmp / "whole.mcap"
    subprocess.run([*NAVHIL, "simulate", "suburban", "-o", str(whole), "--duration", "120"], cwd=ROOT,
                   check=True, capture_output=True, timeout=300)
    folder = tmp / "parts"
    folder.mkdir()
    _split(whole, folder, CUT)
    return whole, folder


def _run(*argv) -> subprocess.CompletedProcess:
    return subprocess.run([*NAVHIL, *map(str, argv)], cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_the_cut_falls_inside_a_packet(drive):
    from tools.capture.reader import Capture

    whole, folder = drive
    with Capture(folder / "drive-20260101T000000-000.mcap") as a:
        tail = b"".join(d for _, d in a.raw("imu440"))
        assert len(tail) % 31, "the first part ends between packets: pick another CUT"
    with Capture(folder) as c, Capture(whole) as w:
        assert [f.seq for f in c.frames(["imu440"])] == [f.seq for f in w.frames(["imu440"])]


def test_evaluate_a_drive_as_the_whole(drive):
    whole, folder = drive
    args = ["--methods", "kf", "--outage-length", "20", "--outages", "50,80", "--json"]
    a, b = _run("evaluate", whole, *args), _run("evaluate", folder, *args)
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    ra, rb = json.loads(a.stdout), json.loads(b.stdout)
    assert ra.pop("capture") == str(whole) and rb.pop("capture") == str(folder)
    assert ra == rb and ra["outages"]


def test_export_and_info_of_a_drive_as_the_whole(drive, tmp_path):
    whole, folder = drive
    for topic in ("/imu", "/gps/fix", "/truth/fix"):
        a, b = tmp_path / "a.csv", tmp_path / "b.csv"
        assert _run("export", whole, "--topic", topic, "--csv", "-o", a).returncode == 0
        r = _run("export", str(folder / "drive-*.mcap"), "--topic", topic, "--csv", "-o", b)
        assert r.returncode == 0, r.stderr
        assert a.read_text() == b.read_text(), topic
    a, b = _run("info", whole, "--json"), _run("info", folder, "--json")
    ra, rb = json.loads(a.stdout), json.loads(b.stdout)
    assert ra["decoders"] == rb["decoders"]  # every byte, frame and checksum alike
    assert rb["messages"] == ra["messages"] + 1  # the IMU read cut in two
    counts = {c["topic"]: c["messages"] for c in ra["channels"]}
    counts["/imu440/raw"] += 1
    assert {c["topic"]: c["messages"] for c in rb["channels"]} == counts
    assert rb["parts"] == [str(p) for p in sorted(folder.iterdir())]


def test_convert_of_a_drive_is_one_capture_with_every_frame(drive, tmp_path):
    from tools.capture.reader import Capture

    whole, folder = drive
    one, parted = tmp_path / "one.mcap", tmp_path / "parted.mcap"
    assert _run("convert", whole, "-o", one).returncode == 0
    r = _run("convert", folder, "-o", parted)
    assert r.returncode == 0, r.stderr
    with Capture(one) as a, Capture(parted) as b:
        assert [(type(f), f.t, getattr(f, "seq", None)) for f in a.frames()] == \
            [(type(f), f.t, getattr(f, "seq", None)) for f in b.frames()]
        assert b"".join(d for _, d in a.raw("imu440")) == b"".join(d for _, d in b.raw("imu440"))
    # the output may not go among the parts it reads, and --device names a dump, not a drive
    inside = _run("convert", folder, "-o", folder / "drive-20260101T000000-000.mcap")
    assert inside.returncode == 2 and inside.stderr.count("\n") == 1, inside.stderr
    named = _run("convert", "--device", f"imu440={folder}", "-o", tmp_path / "x.mcap")
    assert named.returncode == 2 and "drive's parts" in named.stderr, named.stderr
