"""The inputs ``navhil convert`` reads besides captures, one module a format (``classify`` says which a
file is, and which device a dump came from):

- ``raw``: a raw byte dump of one device, no times: split into messages and timed from the device's own
  time tags and its baud (``Retimer``);
- ``timed``: a ``timestamp,hex`` text dump, one read a line (seconds, then its bytes);
- ``canlog``: a CAN log python-can reads (candump ``.log``, ``.asc``, ``.blf``).
"""

from tools.errors import UserError


class InputError(UserError):
    """An input that cannot be converted as asked (one line, naming the file)."""
