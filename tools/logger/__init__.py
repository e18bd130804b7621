"""The engine the onboard logger (``navhil log``) and the HIL bench (``navhil hil-test``) run.

- ``recorder``: ports to frames to a capture, with live fusion and the J1939 output; ``record`` runs a
  live session;
- ``port_readers``: one reader thread per port, which sets its device up first and reopens a port
  that went away;
- ``device_setup``: ping, baud search and configuration of each device;
- ``status``: the status line;
- ``config``: the logger's TOML file;
- ``process``: ``navhil log`` as a subprocess (hil-test and demo run it so);
- ``bench``: a capture replayed into that subprocess and what it recorded compared with what was sent.

It writes captures through ``tools.capture`` and imports nothing of ``tools.cli``.
"""
