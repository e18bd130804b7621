"""The unit's CAN output end (``DIR/out-can``) takes everything a busy unit sends for as long as it sends:
python-can's ``slcan`` bus never reads the adapter's transmit acknowledgements unless the unit calls
``recv``, and an end that waited for the unit to read them stopped taking frames once some 20 KB had
piled up (under a minute of navhil's own 100 Hz ARI + ACCS). Here the foreign unit sends 30 more frames
after each ARI, so that much piles up within a few seconds."""

from __future__ import annotations

from pathlib import Path

from tests.benchkit import run_with_foreign, s1_packets, scenario, serial_capture

CHATTER = 30
PLAN = """
[[checks]]
name = "ari"
message = "ARI"
after = "imu440"
match_within = 5.0
lost_max = 0
"""


def test_a_unit_that_never_reads_its_can_port_has_every_frame_taken(tmp_path: Path) -> None:
    capture = serial_capture(tmp_path / "c.mcap", scenario(5.0), 4, 5.0)
    rc, rep, err, _ = run_with_foreign(capture, tmp_path, PLAN, "--loop", "2",
                                       unit_args=("--chatter", str(CHATTER)))
    n = 2 * s1_packets(capture)
    ari = rep["checks"][0]
    assert rc == 0 and ari["stimuli"] == ari["matched"] == n, (ari, err)
    # every frame of the unit's came through, the last few packets' chatter perhaps cut by the run's end
    assert (CHATTER + 1) * (n - 10) <= rep["outputs"]["out-can"] <= (CHATTER + 1) * n, rep["outputs"]
