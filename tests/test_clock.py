"""Device time -> gateway clock: wraps, drift and positive arrival delays."""

from __future__ import annotations

import itertools
import random

import pytest

from drivers.clock import DeviceClock, counter_step


def test_counter_steps_through_wraps_and_tells_a_restart() -> None:
    seq = [65530, 65534, 2, 10, 10, 11]
    assert [counter_step(a, b, 65536) for a, b in itertools.pairwise(seq)] == [4, 4, 8, 0, 1]
    assert counter_step(11, 3, 65536) is None  # backwards: the unit restarted
    assert counter_step(3, 3 + 32767, 65536) == 32767 and counter_step(3, 3 + 32768, 65536) is None


def test_fit_recovers_offset_and_drift_through_wraps_and_jitter() -> None:
    rng = random.Random(3)
    rate, offset = 1 + 80e-6, 1234.5  # an oscillator 80 ppm fast; gateway clock far from device time
    clock = DeviceClock()  # a 30 s window at 100 Hz
    period = 0.01
    errors = []
    count, last = 0, 0
    for k in range(100_000):  # 1000 s at 100 Hz: the 16-bit counter wraps once
        counter = k % 65536
        count += counter_step(last, counter, 65536) or 0
        last = counter
        t_dev = count * period
        true_gw = offset + rate * t_dev
        delay = 0.0002 + rng.expovariate(1 / 0.0005) + (0.02 if rng.random() < 0.01 else 0.0)
        clock.add(t_dev, true_gw + delay)
        if k > 3000 and k % 499 == 0:
            errors.append(clock.to_gateway(t_dev) - true_gw)
    assert clock.rate == pytest.approx(rate, abs=2e-5)
    # stamps are late by >= 0.2 ms and mostly by < 2 ms; the fit sits on the least-delayed ones
    assert 0.0 < sum(errors) / len(errors) < 0.0006
    assert max(abs(e) for e in errors) < 0.002


def test_no_arrivals_is_an_error() -> None:
    with pytest.raises(ValueError):
        DeviceClock().to_gateway(1.0)
