"""fusion.constraints: NHC / ZUPT measurement models against the true error of a perturbed state, their
filter updates, and the stop detector on a simulated drive."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.errors import IMU440, imu_output
from firmware_sim.trajectory import generate
from fusion import _ins_kernels
from fusion.constraints import (
    ConstraintNoise,
    Constraints,
    MountEstimator,
    StopDetector,
    innovation,
    nhc_model,
    zupt_model,
)
from fusion.ins import dcm, nav_state
from fusion.kf import ImuNoise, Kf, initial_covariance

LAT, LON, H = math.radians(31.93), math.radians(118.81), 18.0
DEG = math.pi / 180.0


def true_nav(heading: float, pitch: float, roll: float, speed: float) -> np.ndarray:
    """A car moving along its body x axis (no side slip): the NHC holds exactly."""
    nav = nav_state(LAT, LON, H, (0.0, 0.0, 0.0), roll, pitch, heading)
    nav[3:6] = dcm(nav)[:, 0] * speed
    return nav


def with_error(nav: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The state an INS with error ``x`` (INS - true) computes: the inverse of the feedback."""
    out = nav.copy()
    _ins_kernels.correct(out, -x)
    return out


angles = st.floats(-0.2, 0.2)
small = st.floats(-1.0, 1.0)


@settings(max_examples=60, deadline=None)
@given(heading=st.floats(0.0, 2 * math.pi), pitch=angles, roll=angles, speed=st.floats(0.0, 35.0),
       dv=st.tuples(small, small, small), psi=st.tuples(small, small, small))
def test_nhc_h_is_the_first_order_change_of_the_body_velocity(heading, pitch, roll, speed, dv, psi):
    nav = true_nav(heading, pitch, roll, speed)
    z_true, _ = nhc_model(nav)
    np.testing.assert_allclose(z_true, 0.0, atol=1e-9)
    x = np.zeros(15)
    x[3:6] = np.array(dv) * 0.5  # up to 0.5 m/s
    x[6:9] = np.array(psi) * 0.01  # up to 0.01 rad
    z, h = nhc_model(with_error(nav, x))
    # What is left beyond H x is second order: |psi| |dV| + |psi|^2 |v|.
    p, v = np.linalg.norm(x[6:9]), np.linalg.norm(x[3:6])
    assert np.max(np.abs(z - h @ x)) <= 2.0 * (p * v + p * p * speed) + 1e-9
    # ...and H x carries the whole first-order part: a 10x smaller error leaves a 100x smaller rest.
    z10, h10 = nhc_model(with_error(nav, x / 10))
    assert np.max(np.abs(z10 - h10 @ (x / 10))) <= 2.0 * (p * v + p * p * speed) / 100 + 1e-9


def test_nhc_h_sees_heading_error_at_speed_and_not_at_rest():
    _, h_moving = nhc_model(true_nav(0.3, 0.0, 0.0, 20.0))
    _, h_still = nhc_model(true_nav(0.3, 0.0, 0.0, 0.0))
    assert abs(h_moving[0, 8]) == pytest.approx(20.0, rel=1e-9)  # yaw error -> lateral velocity
    np.testing.assert_allclose(h_still[:, 6:9], 0.0, atol=1e-12)
    assert np.all(h_moving[:, :3] == 0.0) and np.all(h_moving[:, 9:] == 0.0)


def test_zupt_model_is_the_velocity_itself():
    nav = true_nav(1.0, 0.0, 0.0, 0.0)
    x = np.zeros(15)
    x[3:6] = (0.2, -0.1, 0.05)
    z, h = zupt_model(with_error(nav, x))
    np.testing.assert_allclose(z, x[3:6], atol=1e-12)
    np.testing.assert_allclose(innovation(z, h, x), 0.0, atol=1e-12)


def filter_with_uncertain_velocity(yaw_std: float = 2 * DEG) -> Kf:
    return Kf(initial_covariance(LAT, H, (3.0, 3.0, 3.0), (1.0, 1.0, 1.0), (0.5 * DEG, 0.5 * DEG, yaw_std),
                                 ImuNoise()))


def test_nhc_update_recovers_a_lateral_velocity_error():
    nav = true_nav(0.0, 0.0, 0.0, 10.0)  # northbound: lateral = east, vertical = up
    x_err = np.zeros(15)
    x_err[3] = 0.6
    x_err[5] = -0.3
    kf = filter_with_uncertain_velocity(yaw_std=0.05 * DEG)  # else a yaw error explains it as well
    for _ in range(3):
        assert kf.update(*nhc_model(with_error(nav, x_err)), 0.05, math.inf)
    assert kf.x[3] == pytest.approx(0.6, abs=0.05)
    assert kf.x[5] == pytest.approx(-0.3, abs=0.05)
    assert abs(kf.x[4]) < 0.05  # along-track velocity is not observed by the NHC


def test_zupt_update_recovers_the_velocity_and_the_gate_rejects_a_moving_car():
    nav = true_nav(2.0, 0.0, 0.0, 0.0)
    x_err = np.zeros(15)
    x_err[3:6] = (0.3, -0.2, 0.1)
    kf = filter_with_uncertain_velocity()
    assert kf.update(*zupt_model(with_error(nav, x_err)), 0.02, math.inf)
    np.testing.assert_allclose(kf.x[3:6], x_err[3:6], atol=0.01)
    p_before = kf.p.copy()
    moving = true_nav(2.0, 0.0, 0.0, 8.0)  # 8 m/s is no stop: far outside the 3-dof gate
    assert not kf.update(*zupt_model(moving), 0.02, 30.0)
    np.testing.assert_array_equal(kf.p, p_before)


def test_constraints_respect_their_interval_and_count():
    c = Constraints(ConstraintNoise(interval=0.2))
    kf = filter_with_uncertain_velocity()
    nav = true_nav(0.5, 0.0, 0.0, 12.0)
    for k in range(20):  # 1 s of 20 Hz epochs
        c.apply(kf, nav, k * 0.05, still=False)
    assert c.accepted["nhc"] == 5 and c.accepted["zupt"] == 0
    c.apply(kf, true_nav(0.5, 0.0, 0.0, 0.0), 2.0, still=True)
    assert c.accepted["zupt"] == 1


@pytest.fixture(scope="module")
def suburban_imu():
    truth = generate("suburban", 100.0)
    imu = imu_output(truth, IMU440, seed=3)  # the whole drive: its stops, brakings and pull-aways
    return truth.speed, np.column_stack([np.full(len(truth.t), 0.01), imu.accel, imu.gyro])


def test_stop_detector_finds_the_stops_and_never_fires_while_slowing_or_creeping(suburban_imu):
    speed, samples = suburban_imu
    det = StopDetector()
    quiet = np.zeros(len(speed) // 5, bool)
    for k in range(len(quiet)):
        det.add(samples[5 * k : 5 * k + 5])
        quiet[k] = det.quiet
    epoch_speed = speed[4::5][: len(quiet)]
    # The verdict covers the last 3 s: a stop counts once the car has stood for all of them.
    window = np.lib.stride_tricks.sliding_window_view(speed[: 5 * len(quiet)], 300)[::5]
    top = np.r_[np.full(59, np.inf), window.max(axis=1)][: len(quiet)]
    stopped = top < 0.01
    slow_moving = (epoch_speed > 0.5) & (epoch_speed < 4.0)  # under the interlock: braking, pulling away
    assert stopped.sum() > 1000 and slow_moving.sum() > 200
    assert quiet[stopped].mean() > 0.9
    assert not quiet[slow_moving].any()


def test_stop_detector_interlock_on_the_filters_speed():
    det = StopDetector()
    rng = np.random.default_rng(0)
    noise = ImuNoise()
    for _ in range(80):  # 4 s of white noise only: as quiet as an IMU gets
        rows = np.column_stack([np.full(5, 0.01), rng.standard_normal((5, 3)) * noise.accel_vrw * 10,
                                rng.standard_normal((5, 3)) * noise.gyro_arw * 10])
        det.add(rows)
    assert det.quiet
    assert det.still(true_nav(0.0, 0.0, 0.0, 0.5))
    assert not det.still(true_nav(0.0, 0.0, 0.0, 5.0))


def test_mount_estimator_finds_the_installations_misalignment_and_the_nhc_then_holds():
    pitch, yaw = math.radians(7.0), math.radians(-5.0)  # vehicle forward axis seen in the IMU's body axes
    forward = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
    est = MountEstimator(min_samples=10)
    rng = np.random.default_rng(2)
    navs = []
    for k in range(30):
        nav = nav_state(LAT, LON, H, (0.0, 0.0, 0.0), rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05),
                        rng.uniform(0, 2 * math.pi))
        nav[3:6] = dcm(nav) @ forward * rng.uniform(6.0, 25.0)  # the car moves along its own axis
        navs.append(nav)
        assert (est.body_to_vehicle is None) == (k < 10)
        est.add(nav)
    slow = navs[0].copy()
    slow[3:6] *= 0.1  # under min_speed: not counted
    est.add(slow)
    assert est.samples == 30
    assert est.angles == pytest.approx((pitch, yaw), abs=1e-9)
    r = est.body_to_vehicle
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    for nav in navs:
        assert np.max(np.abs(nhc_model(nav)[0])) > 0.5  # the misalignment seen as side / vertical motion
        np.testing.assert_allclose(nhc_model(nav, r)[0], 0.0, atol=1e-9)
