"""The hybrid's output in an outage (``Hybrid._corrected``) is the outage window's A-INS corrected by KF2's
delta P_C and the extrapolated prediction, turned back from the window's axes and scaled to radians: to
the bit the array formula of ``from_window`` and ``fusion.kf.metres_to_state``, in both learning frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion.hybrid import Hybrid, HybridConfig, from_window
from fusion.ins import IMU440_TO_BODY, Strapdown, nav_state
from fusion.kf import CompassWindow, ImuNoise, Kf, initial_covariance, metres_to_state
from fusion.navigator import EpochView


def _expected(view: EpochView, pred: list[tuple[float, np.ndarray]], heading: float, frame: str) -> tuple:
    tau = view.t - view.window.start
    tau1, y1 = pred[-1]
    if len(pred) == 2:
        tau0, y0 = pred[0]
        y1 = y1 + (y1 - y0) * (tau - tau1) / (tau1 - tau0)
    y = from_window(y1, heading) if frame == "window" else y1
    nav = view.window.ains.nav
    dpc = view.window.delta_p_c
    s = metres_to_state(nav[0], nav[2])
    return (nav[0] - dpc[0] - y[1] * s[0], nav[1] - dpc[1] - y[0] * s[1], nav[2] - dpc[2] - y[2])


@pytest.mark.parametrize("frame", ["window", "enu"])
def test_outage_output_is_the_array_formula_to_the_bit(frame):
    rng = np.random.default_rng(2)
    hybrid = Hybrid(HybridConfig(frame=frame), IMU440_TO_BODY)
    for trial in range(200):
        nav = nav_state(rng.uniform(-1.4, 1.4), rng.uniform(-3.0, 3.0), rng.uniform(-100.0, 3000.0),
                        rng.normal(0.0, 20.0, 3), 0.01, -0.02, rng.uniform(0.0, 2 * math.pi))
        ins = Strapdown(nav, np.zeros(6))
        p0 = initial_covariance(nav[0], nav[2], (3, 3, 5), (0.1, 0.1, 0.1), (0.01, 0.01, 0.05), ImuNoise())
        kf1 = Kf(p0, ImuNoise())
        window = CompassWindow()
        window.restart(ins, kf1, 100.0)
        window.kf.x[:3] = rng.normal(0.0, 1e-6, 3) * (1.0, 1.0, 1e6)  # KF2's delta P_C (rad, rad, m)
        t = 100.0 + rng.uniform(1.0, 45.0)
        view = EpochView(t, ins, kf1, window, False, True, False, 100.0, np.zeros((5, 7)))
        heading = rng.uniform(0.0, 2 * math.pi)
        hybrid._heading, hybrid._sin_cos = heading, (math.sin(heading), math.cos(heading))
        hybrid._pred.clear()
        tau1 = math.floor(t - 100.0)
        if trial % 4:  # two predictions to extrapolate from, else one
            hybrid._pred.append((tau1 - 1.0, rng.normal(0.0, 30.0, 3)))
        hybrid._pred.append((tau1, rng.normal(0.0, 30.0, 3)))
        got = hybrid._corrected(view)
        want = _expected(view, list(hybrid._pred), heading, frame)
        assert np.array(got).tobytes() == np.array(want, dtype=np.float64).tobytes()
