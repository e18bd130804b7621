"""The MCAP layer: everything navhil does with capture files, and nothing of the logger or the command line.

- ``writer``: ``CaptureWriter``, a capture written in chunks of a second, under its name only when whole;
- ``reader``: ``Capture``, a capture read back, its frames decoded afresh from the raw channels;
- ``recover``: a killed or damaged capture rewritten with every message that verifies;
- ``mcap_scan``: MCAP records read so that damage costs only itself;
- ``atomic``: the rules of output files (temporaries, renames, the logger's locked ``.part``);
- ``codecs``: frames to protobuf messages and back, the CAN frame's text form; ``schemas/``: navhil's
  own protobuf messages;
- ``dumps/``: the inputs ``navhil convert`` reads, one module a format; ``convert``: dumps, CAN logs and
  captures into one capture;
- ``simulated``: a simulated (or imported) drive as a capture;
- ``info``: what a capture holds, as a report; ``export``: one channel as CSV;
- ``evaluation``: a capture's frames and truth through the fusion methods' GPS outages;
- ``batch``: the same per-file work over many files on Dask.

This module holds the names every part of the layer shares. Nothing here imports ``tools.logger`` or
``tools.cli``; those import this.
"""

from tools.errors import UserError

RAW_ENCODING = "application/octet-stream"  # schema-less bytes, exactly as the port delivered them
CAN_DEVICE = "can"


class CaptureError(UserError):
    """A capture that cannot be read or written as asked."""


def raw_topic(device: str) -> str:
    return f"/{device}/raw"
