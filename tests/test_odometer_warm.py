"""``fusion.navigator.warm`` covers the wheel-speed aid: after it, a drive with the vehicle's wheel speed
through a Navigator of an ``-odo`` method loads no numba kernel. Three seconds at rest carry no wheel
speed, so the aid must load its update kernel when it is made. Each method runs in a process of its own,
where numba has loaded nothing yet; the drive is the simulated suburban one for 150 s, long enough for
the scale factor to be learned and the wheel speed to aid the filter."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SECONDS = 150.0

SCRIPT = """
import heapq, json, sys
from numba.core.registry import CPUDispatcher
from drivers import j1939, registry
from firmware_sim.streams import drive
from fusion import navigator

def loaded():
    return {f"{name}.{attr}": len(v.overloads) for name, mod in list(sys.modules.items())
            if name.startswith("fusion") for attr, v in vars(mod).items() if isinstance(v, CPUDispatcher)}

method, seconds = sys.argv[1], float(sys.argv[2])
d = drive("suburban", seed=1, duration=seconds)
streams = []
for name, schedule in d.streams.items():
    dec = registry.get(name).decoder(d.devices[name]["baud"])
    streams.append([f for t, data in schedule for f in dec.feed(data, t)] + dec.finish())
bus = j1939.Decoder()
streams.append([f for t, msg in d.bus for f in bus.feed_message(msg)])
frames = list(heapq.merge(*streams, key=lambda f: f.t))
navigator.warm(method)
before = loaded()
nav = navigator.Navigator(method)
solutions = sum(len(nav.step(f)) for f in frames) + len(nav.finish())
after = loaded()
aid = nav.parts.corrector.odometer
print(json.dumps({"solutions": solutions, "updates": aid.accepted["kf1"],
                  "new": {k: n for k, n in after.items() if n > before.get(k, 0)}}))
"""


@pytest.mark.parametrize("method", ["kf-odo", "kf-nhc-odo"])
def test_a_drive_with_wheel_speed_after_warm_loads_no_kernel(method: str) -> None:
    r = subprocess.run([sys.executable, "-c", SCRIPT, method, str(SECONDS)], capture_output=True, text=True,
                       cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.splitlines()[-1])
    assert got["solutions"] > 1000  # aligned and navigating, 20 Hz
    assert got["updates"] > 100  # the wheel speed aided the filter inside the drive
    assert got["new"] == {}, f"kernels loaded inside the loop: {got['new']}"
