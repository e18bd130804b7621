"""The HIL bench: a capture replayed onto a unit's ports with the faults of a test plan, the unit's
outputs recorded and checked (``navhil replay``, docs/bench.md).

- ``plan``: the TOML test plan, checked with one-line errors;
- ``run``: the ports, the devices answering, the unit's outputs recorded, ``RESULT.mcap``;
- ``outputs``: the unit's outputs as the bench reads them (its CAN output's adapter, serial outputs);
- ``checks``: rates, gaps, latency from the stimulus, values, behaviour around faults;
- ``report``: the verdict as a table, JSON, JUnit XML and a PNG.

The fault transforms themselves are pure functions in ``hil.faults``; the device side of a run is
``hil.stimulus``. This room may use ``tools.logger`` and ``tools.capture``, never ``tools.cli``.
"""
