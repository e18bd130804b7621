"""The engine the onboard logger (``navhil log``) and the HIL bench (``navhil hil-test``) run.

- ``recorder``: ports to frames to a capture, with live fusion and the J1939 output; ``record`` runs a
  live session;
- ``port_readers``: a thread per port, which sets its device up first and reopens a port that went
  away, and one thread (``PortHub``) that reads every set-up serial port;
- ``device_setup``: ping, baud search and configuration of each device;
- ``status``: the status line, and the status as JSON (``--status-file``);
- ``parts``: when a split run starts a new part, and the free-space guard (``--keep-free``);
- ``gps_time``: the host clock against the GPS receiver's UTC (``/time/gps``);
- ``navhil-log.service``: the systemd unit that runs the logger at boot (docs/logger.md);
- ``config``: the logger's TOML file;
- ``process``: ``navhil log`` as a subprocess (hil-test and demo run it so);
- ``bench``: a capture replayed into that subprocess and what it recorded compared with what was sent.

It writes captures through ``tools.capture`` and imports nothing of ``tools.cli``.
"""
