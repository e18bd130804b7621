"""Strapdown INS: perfect IMU data integrate back to the truth; increments, gaps, mounting; kernels = twin."""

import importlib
import math
import os
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from firmware_sim.segments import scenario_from_dict
from firmware_sim.trajectory import generate
from fusion import _ins_kernels, earth
from fusion._twin_kernels import interpreted
from fusion.ins import IMU440_TO_BODY, EpochBuffer, Strapdown, attitude, nav_state

DEG = math.pi / 180.0


def integrate(truth, f_s, w_s, mount=IMU440_TO_BODY, t=None):
    """Run the INS over sensor-axes samples (at times ``t``, default the truth's) from the truth's first
    state; returns (sample index -> nav at the epochs' ends, the epoch buffer)."""
    t = truth.t[: len(f_s)] if t is None else t
    buf = EpochBuffer()
    buf.add(t[0], f_s[0], w_s[0])
    nav0 = nav_state(truth.lat[0], truth.lon[0], truth.height[0], truth.vel_enu[0], truth.roll[0],
                     truth.pitch[0], truth.heading[0])
    ins = Strapdown(nav0, buf.first, mount)
    out = {}
    for k in range(1, len(t)):
        samples = buf.add(t[k], f_s[k], w_s[k])
        if samples is not None:
            ins.epoch(samples)
            out[k] = ins.nav.copy()
    return out, buf


def position_error(nav, truth, k):
    enu = earth.llh_to_enu(nav[0], nav[1], nav[2], truth.lat[k], truth.lon[k], truth.height[k])
    return np.linalg.norm(enu)


def test_perfect_imu_follows_the_truth_for_ten_minutes_unaided():
    truth = generate("suburban")
    n = 60000 + 1
    f_s, w_s = truth.sensor_axes()
    navs, _ = integrate(truth, f_s[:n], w_s[:n])
    assert truth.distance[n - 1] > 5000.0
    err = max(position_error(nav, truth, k) for k, nav in navs.items() if k % 1000 == 0)
    assert err < 1.0, f"max position error {err:.3f} m"
    nav = navs[n - 1]
    assert_allclose(nav[3:6], truth.vel_enu[n - 1], atol=0.01)
    roll, pitch, heading = attitude(nav)
    assert_allclose([roll, pitch], [truth.roll[n - 1], truth.pitch[n - 1]], atol=1e-5)
    assert abs((heading - truth.heading[n - 1] + math.pi) % (2 * math.pi) - math.pi) < 1e-5


def fine_reference(w_of_t, f_of_t, T, steps=2000):
    """Rotation vector and velocity increment (start body frame) over [0, T] by fine midpoint steps."""
    rot = Rotation.identity()
    dv = np.zeros(3)
    h = T / steps
    for i in range(steps):
        tm = (i + 0.5) * h
        half = rot * Rotation.from_rotvec(w_of_t(tm) * h / 2)
        dv += half.apply(f_of_t(tm)) * h
        rot = rot * Rotation.from_rotvec(w_of_t(tm) * h)
    return rot.as_rotvec(), dv


def test_coning_and_sculling_corrections_match_a_fine_integration():
    # a rate vector of 1 rad/s turning at 0.5 Hz about z (coning) with a lateral specific force swinging
    # with it (sculling); five 10 ms samples make one epoch, as in the INS
    om = 2 * np.pi * 0.5

    def w(t):
        return np.array([np.cos(om * t), np.sin(om * t), 0.1])

    def f(t):
        return np.array([0.0, 2.0 * np.cos(om * t), 9.8])

    ts = np.linspace(0.0, 0.05, 6)
    samples = np.array([[0.01, *f(t), *w(t)] for t in ts[1:]])
    prev = np.array([*f(0.0), *w(0.0)])
    dv, dth, dt = _ins_kernels.increments(np.zeros(16), samples, prev, np.eye(3))
    ref_th, ref_dv = fine_reference(w, f, 0.05)
    assert dt == pytest.approx(0.05)
    # the plain sums of the trapezoid increments, without the corrections
    both = np.vstack([prev, samples[:, 1:]])
    plain_dv, plain_th = np.split((0.5 * (both[1:] + both[:-1]) * 0.01).sum(axis=0), 2)
    assert np.linalg.norm(dth - ref_th) < np.linalg.norm(plain_th - ref_th) / 5
    assert np.linalg.norm(dv - ref_dv) < np.linalg.norm(plain_dv - ref_dv) / 20
    assert_allclose(dth, ref_th, atol=1e-5)
    assert_allclose(dv, ref_dv, atol=5e-4)


def drive(*segments):
    start = {"lat": 32.0, "lon": 118.8, "height": 20.0, "heading": 30.0}
    return generate(scenario_from_dict({"start": start, "segments": list(segments)}))


@pytest.fixture(scope="module")
def short():
    return drive({"kind": "accelerate", "speed": 15.0}, {"kind": "curve", "angle": 90, "radius": 200},
                 {"kind": "cruise", "duration": 20})


def test_lost_samples_stretch_the_epoch_instead_of_counting_as_one_period(short):
    f_s, w_s = short.sensor_axes()
    drop = np.arange(7, len(short.t) - 10, 37)
    keep = np.setdiff1d(np.arange(len(short.t)), drop)
    navs, buf = integrate(short, f_s[keep], w_s[keep], t=short.t[keep])
    assert buf.missing == len(drop) and buf.gaps == len(drop)
    last = max(navs)
    assert position_error(navs[last], short, keep[last]) < 0.5  # each gap bridged over its real 20 ms
    # the same samples re-stamped as if none was lost: the INS falls behind by the missing time
    squeezed, buf = integrate(short, f_s[keep], w_s[keep], t=short.t[0] + np.arange(len(keep)) / short.rate)
    assert buf.missing == 0
    end = max(squeezed)
    assert position_error(squeezed[end], short, keep[end]) > 10.0


def test_mounting_from_configuration(short):
    # a sensor mounted turned 90 deg about the body's up axis and upside down
    c_bs = Rotation.from_euler("zx", [90, 180], degrees=True).as_matrix()
    f_s, w_s = short.sensor_axes(c_bs)
    navs, _ = integrate(short, f_s, w_s, mount=c_bs.T)
    ref, _ = integrate(short, *short.sensor_axes())
    k = max(navs)
    assert_allclose(navs[k], ref[k], rtol=0, atol=1e-9)
    assert position_error(navs[k], short, k) < 0.05


def test_kernels_agree_with_their_numpy_twin(short):
    twin = interpreted("fusion._ins_kernels")
    f_s, w_s = short.sensor_axes()
    samples = np.column_stack([np.full(5, 0.01), f_s[1000:1005], w_s[1000:1005]])
    prev = np.concatenate([f_s[999], w_s[999]])
    nav = nav_state(short.lat[999], short.lon[999], short.height[999], short.vel_enu[999], 0.01, -0.02, 1.0,
                    (0.01, -0.02, 0.03), (1e-4, -2e-4, 3e-4))
    a, b = nav.copy(), nav.copy()
    fa, dta = _ins_kernels.propagate(a, samples, prev, IMU440_TO_BODY)
    fb, dtb = twin.propagate(b, samples, prev, IMU440_TO_BODY)
    assert_allclose(a, b, rtol=1e-13, atol=1e-15)
    assert_allclose(fa, fb, rtol=1e-13)
    assert dta == dtb
    x = np.linspace(-1e-6, 1e-6, 15)
    _ins_kernels.correct(a, x)
    twin.correct(b, x)
    assert_allclose(a, b, rtol=1e-13, atol=1e-15)


@given(st.lists(st.tuples(st.integers(1, 4), st.floats(-0.24, 0.24)), min_size=1, max_size=200))
def test_epochs_count_whole_periods_whatever_the_jitter_and_the_gaps(steps):
    buf = EpochBuffer(rate=100.0, per_epoch=5)
    buf.add(0.0, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0))
    ticks, epochs = 0, []
    for periods, jitter in steps:
        ticks += periods
        out = buf.add((ticks + jitter) / 100.0, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0))
        if out is not None:
            epochs.append(out)
    assert buf.missing == sum(p - 1 for p, _ in steps)
    for e in epochs:
        n = round(e[:, 0].sum() * 100.0)
        assert 5 <= n < 5 + 4  # full epochs, overshooting by less than one sample's gap
        assert_allclose(e[:, 0] * 100.0, np.round(e[:, 0] * 100.0), atol=1e-12)
    emitted = sum(round(e[:, 0].sum() * 100.0) for e in epochs)
    assert emitted <= ticks < emitted + 5 + 4


def test_a_kernel_calling_a_changed_kernel_in_another_file_is_not_served_stale(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    callee = tmp_path / "nbdep_callee.py"
    header = "from numba import njit\n\n\n@njit(cache=True)\ndef value():\n"
    caller = textwrap.dedent("""
        from numba import njit
        import nbdep_callee as c
        from drivers.numba_cache import refresh


        @njit(cache=True)
        def plain():
            return c.value()


        @njit(cache=True)
        def guarded():
            return c.value()


        refresh({"guarded": guarded}, c)
        """)
    (tmp_path / "nbdep_caller.py").write_text(caller)

    def load():
        for name in ("nbdep_caller", "nbdep_callee"):
            sys.modules.pop(name, None)
        return importlib.import_module("nbdep_caller")

    callee.write_text(header + "    return 1\n")
    m = load()
    assert (m.plain(), m.guarded()) == (1, 1)  # both compiled and written to the cache
    callee.write_text(header + "    return 2\n")
    later = os.stat(tmp_path / "nbdep_caller.py").st_mtime + 5
    os.utime(callee, (later, later))
    m = load()
    assert m.guarded() == 2
    assert m.plain() == 1  # what numba alone serves: the old callee compiled into the cached caller
