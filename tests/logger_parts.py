"""What the tests of a day's files share (``test_split.py``, ``test_keep_free.py``): a real ``navhil log``
fed the devices' streams on ptys for some seconds, without set-up or fusion, and stopped with Ctrl-C."""

from __future__ import annotations

from pathlib import Path

from tests.test_logger import FLAGS, start_logger, stop_logger, stream, wait_drained, write_streams


def record(ports, output: Path, seconds: float, *options: str) -> tuple[dict, str]:
    """``navhil log -o OUTPUT --method none --no-setup OPTIONS...`` on ``ports`` (the ``ports``
    fixture) while every device's stream of ``seconds`` is written; the streams (device -> (times,
    writes)) and the logger's stderr. Asserts that it exited 0."""
    streams = {name: stream(name, 0.0, seconds) for name in FLAGS}
    proc = start_logger(ports, output, "--method", "none", "--no-setup", *options)
    _, writers = write_streams(ports, streams)
    for w in writers:
        w.join(seconds + 30)
    for p in ports.values():
        wait_drained(p)
    rc, err = stop_logger(proc)
    assert rc == 0, err
    return streams, err
