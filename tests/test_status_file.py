"""``navhil log --status-file PATH``: the status as one JSON line, rewritten each second atomically (a
reader never sees a part of one); ``--status-every S``: the spacing of the status lines on stderr (the
journal's, under systemd)."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import pytest

from tests.test_logger import (
    FLAGS,
    NAVHIL,
    ROOT,
    ports,  # noqa: F401  (a fixture)
    start_logger,
    stop_logger,
    stream,
    wait_drained,
    write_streams,
)


def test_the_status_file_is_always_one_whole_json_line_and_says_the_end(ports, tmp_path):  # noqa: F811
    status = tmp_path / "status.json"
    out = tmp_path / "drive.mcap"
    streams = {name: stream(name, 0.0, 4.0) for name in FLAGS}
    proc = start_logger(ports, out, "--method", "none", "--no-setup", "--status-file", str(status),
                        "--status-every", "1000")
    _, writers = write_streams(ports, streams)
    seen = []
    deadline = time.monotonic() + 60
    while any(w.is_alive() for w in writers) and time.monotonic() < deadline:
        if status.exists():
            text = status.read_text()
            assert text.endswith("\n") and text.count("\n") == 1, text  # whole, never torn
            seen.append(json.loads(text))
        time.sleep(0.01)
    for p in ports.values():
        wait_drained(p)
    rc, err = stop_logger(proc)
    assert rc == 0, err
    assert len(seen) > 50
    recording = [s for s in seen if s["state"] == "recording"]
    assert recording and all(s["file"] == str(out) + ".part" for s in recording)
    assert max(s["devices"]["imu440"]["rate_hz"] for s in recording) > 50  # 100 Hz sent
    assert max(s["devices"]["imu440"]["frames"] for s in recording) > 0
    assert all(s["free_bytes"] > 0 and s["run_bytes"] >= s["file_bytes"] > 0 for s in recording)
    assert [s["uptime_s"] for s in recording] == sorted(s["uptime_s"] for s in recording)
    final = json.loads(status.read_text())
    assert final["state"] == "stopped" and final["file"] == str(out)
    assert final["devices"]["imu440"]["frames"] == len(streams["imu440"][1])
    # --status-every 1000: no status line in these few seconds, only the lines worth a user's eye
    assert " Hz" not in err, err
    assert not list(tmp_path.glob(".status.json.*"))  # no temporary left


def test_status_lines_come_at_the_default_second_without_the_option(ports, tmp_path):  # noqa: F811
    args = [a for name, p in ports.items() for a in (FLAGS[name], str(p.link))]
    log = tmp_path / "stderr.txt"
    with open(log, "w") as f:
        argv = [*NAVHIL, "log", *args, "-o", str(tmp_path / "drive.mcap"), "--method", "none", "--no-setup"]
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=f, text=True)
        try:
            deadline = time.monotonic() + 60
            while log.read_text().count(" Hz") < 3 * len(FLAGS) and time.monotonic() < deadline:
                assert proc.poll() is None, log.read_text()
                time.sleep(0.1)
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(30)
    assert proc.returncode == 0, log.read_text()
    assert log.read_text().count(" Hz") >= 3 * len(FLAGS)  # a line a second, each naming every device


@pytest.mark.parametrize("where, words", [("gone/s.json", "gone"), ("/dev/null", "not a regular file"),
                                          (".", "is a directory")])
def test_a_status_file_that_cannot_be_one_is_one_line_before_any_port_is_opened(tmp_path, where, words):
    r = subprocess.run([*NAVHIL, "log", "--imu", str(tmp_path / "no-such-port"), "-o",
                        str(tmp_path / "d.mcap"), "--method", "none", "--status-file",
                        str(tmp_path / where)], cwd=ROOT, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and words in r.stderr and "no-such-port" not in r.stderr, r.stderr


def test_a_full_disk_leaves_the_status_saying_failed(ports, small_disk, tmp_path):  # noqa: F811
    status = tmp_path / "status.json"
    out = small_disk / "drive.mcap"
    proc = start_logger(ports, out, "--method", "none", "--no-setup", "--quiet", "--status-file", str(status))
    _, writers = write_streams(ports, {name: stream(name, 0.0, 30.0) for name in FLAGS})
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        for w in writers:
            w.kill()
    assert proc.returncode != 0 and "No space left on device" in err
    final = json.loads(status.read_text())
    assert final["state"] == "failed" and final["file"] == str(out) + ".part"
