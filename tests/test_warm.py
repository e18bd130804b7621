"""``fusion.navigator.warm``, the one kernel warm-up (the logger's before it opens a port, the install
step's): after it, a drive through a Navigator of the same method loads no numba kernel, so no compile
or cache load lands in a live loop. Each method runs in a process of its own, where numba has loaded
nothing yet; the drive is the simulated suburban one for 150 s with the vehicle's wheel speed on CAN,
long enough for the hybrid's first fit and for the wheel speed, its scale factor learned, to aid the
filter."""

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
aid = getattr(nav.parts.corrector, "odometer", None)
print(json.dumps({"solutions": solutions, "fits": getattr(nav.parts.corrector, "fits", None),
                  "speed_updates": None if aid is None else aid.accepted["kf1"],
                  "new": {k: n for k, n in after.items() if n > before.get(k, 0)}}))
"""


def run_after_warm(method: str) -> dict:
    r = subprocess.run([sys.executable, "-c", SCRIPT, method, str(SECONDS)], capture_output=True, text=True,
                       cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


@pytest.mark.parametrize("method", [
    "kf",
    "eitf-lssvm-narx-kf",  # the paper's: the EITF de-noiser, and the learner's kernels at its first fit
    # the constraints' update kernel, which three seconds at rest never reach: loaded as they are made
    "kf-nhc",
    # the wheel-speed aid, which three seconds at rest (no wheel speed) never reach: loaded as it is made
    "kf-odo",
    "kf-nhc-odo",
])
def test_a_drive_after_warm_loads_no_kernel(method: str) -> None:
    got = run_after_warm(method)
    assert got["solutions"] > 1000  # aligned and navigating, 20 Hz
    if method == "eitf-lssvm-narx-kf":
        assert got["fits"] >= 1  # the learner was fitted inside the drive
    if method.endswith("-odo"):
        assert got["speed_updates"] > 100  # the wheel speed aided the filter inside the drive
    assert got["new"] == {}, f"kernels loaded inside the loop: {got['new']}"
