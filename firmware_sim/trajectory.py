"""Ground truth of a land-vehicle drive on WGS-84, and what a perfect IMU would measure along it.

``generate(scenario, rate)`` turns a scenario's segments (``segments.py``) into sampled truth: position
(geodetic), velocity and acceleration (ENU), attitude, and the body-frame specific force and angular
rate of an ideal IMU there, Earth rotation, transport rate and Coriolis included. The trajectory itself is
deterministic (no seed); the sensor error models take the seeds.

Frames: navigation ENU; body x forward, y left, z up (docs/method.md#frames-and-axes). Attitude as
``drivers.attitude`` defines it, with yaw (counter-clockwise from east) kept beside the heading. The
IMU-440's sensor axes are x forward, y right, z down: ``BODY_TO_SENSOR``.

The vehicle moves along its body x axis (no side slip); it pitches with the road grade and, on its
suspension, with longitudinal acceleration, and rolls with lateral acceleration (``Vehicle``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drivers import attitude
from firmware_sim.segments import Plan, Scenario, load_scenario, plan
from fusion import earth

Array = NDArray[np.float64]
BODY_TO_SENSOR = np.diag([1.0, -1.0, -1.0])  # C_b^s: forward-left-up -> forward-right-down


@dataclass(frozen=True)
class Truth:
    """Sampled ground truth at ``rate`` Hz; ``t`` in s from the start of the scenario.

    Geodetic ``lat``, ``lon`` (rad), ``height`` (m, ellipsoid); ``vel_enu`` (m/s), ``acc_enu`` (m/s^2,
    time derivative of ``vel_enu``); ``roll``, ``pitch``, ``yaw`` (rad, module convention); ``speed``
    (m/s) and ``distance`` (m) along the route; ``specific_force`` (m/s^2) and ``angular_rate`` (rad/s,
    inertial, omega_ib) in body axes: what a perfect IMU at the body origin reads.
    """

    scenario: Scenario
    rate: float
    t: Array
    lat: Array
    lon: Array
    height: Array
    vel_enu: Array
    acc_enu: Array
    roll: Array
    pitch: Array
    yaw: Array
    speed: Array
    distance: Array
    specific_force: Array
    angular_rate: Array

    @property
    def heading(self) -> Array:
        """True heading (rad, clockwise from north, in [0, 2 pi))."""
        return attitude.heading(self.yaw)

    @property
    def dcm(self) -> Array:
        """C_b^n, body to ENU (``(n, 3, 3)``)."""
        return attitude.dcm(self.roll, self.pitch, self.yaw)

    def sensor_axes(self, body_to_sensor: Array = BODY_TO_SENSOR) -> tuple[Array, Array]:
        """Specific force (m/s^2) and angular rate (rad/s) in the IMU's own axes (default IMU-440:
        x forward, y right, z down; a level unit at rest reads z = -g)."""
        return self.specific_force @ body_to_sensor.T, self.angular_rate @ body_to_sensor.T


def generate(scenario: Scenario | str, rate: float = 100.0) -> Truth:
    """The truth of ``scenario`` (or a scenario name / path) sampled at ``rate`` Hz."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    p: Plan = plan(scenario)
    n = int(np.floor(p.duration * rate + 1e-9)) + 1
    t = np.arange(n) / rate
    veh, st = scenario.vehicle, scenario.start

    distance, s, a, jerk = p.speed.evaluate(t)
    yaw_int, r, r_dot, _ = p.yaw_rate.evaluate(t)
    _, gam, gam_dot, _ = p.grade.evaluate(t)
    yaw = (0.5 * np.pi - st.heading) + yaw_int
    roll = veh.roll_gradient * s * r  # lateral acceleration s * r, rolling to the outside of the turn
    roll_dot = veh.roll_gradient * (a * r + s * r_dot)
    pitch = gam + veh.pitch_gradient * a
    pitch_dot = gam_dot + veh.pitch_gradient * jerk

    # Velocity along the road's tangent u(grade, yaw), and its exact time derivative.
    cg, sg, cy, sy = np.cos(gam), np.sin(gam), np.cos(yaw), np.sin(yaw)
    u = np.stack([cg * cy, cg * sy, sg], axis=-1)
    du_dg = np.stack([-sg * cy, -sg * sy, cg], axis=-1)
    du_dy = np.stack([-cg * sy, cg * cy, np.zeros(n)], axis=-1)
    vel = s[:, None] * u
    acc = a[:, None] * u + s[:, None] * (gam_dot[:, None] * du_dg + r[:, None] * du_dy)

    lat, lon, height = _integrate_position(t, vel, st.lat, st.lon, st.height)

    c_nb = attitude.dcm(roll, pitch, yaw)
    w_ie = earth.earth_rate_enu(lat)
    w_en = earth.transport_rate_enu(lat, height, vel)
    g = np.zeros((n, 3))
    g[:, 2] = -earth.gravity(lat, height)
    f_n = acc + np.cross(2.0 * w_ie + w_en, vel) - g
    # Body rate relative to ENU from the Euler angle rates, then the rotation of ENU itself.
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    w_nb = np.stack([roll_dot + r * sp, r * sr * cp - pitch_dot * cr, r * cr * cp + pitch_dot * sr], axis=-1)
    w_ib = w_nb + np.einsum("nji,nj->ni", c_nb, w_ie + w_en)
    f_b = np.einsum("nji,nj->ni", c_nb, f_n)
    return Truth(scenario, float(rate), t, lat, lon, height, vel, acc, roll, pitch, yaw, s, distance, f_b,
                 w_ib)


def _cumtrapz(y: Array, dt: float) -> Array:
    out = np.empty_like(y)
    out[0] = 0.0
    np.cumsum(0.5 * dt * (y[1:] + y[:-1]), out=out[1:])
    return out


def _integrate_position(t: Array, vel: Array, lat0: float, lon0: float, h0: float
                        ) -> tuple[Array, Array, Array]:
    """Geodetic position from the ENU velocity by the trapezoid rule (error ~ dt^2 * change of
    acceleration / 12, micrometres here). Latitude enters its own rate through RM, so that integral is
    repeated until it settles (the change is below 1e-15 rad after three passes)."""
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    height = h0 + _cumtrapz(vel[:, 2], dt)
    lat = np.full(len(t), lat0)
    for _ in range(3):
        rm, _ = earth.radii(lat)
        lat = lat0 + _cumtrapz(vel[:, 1] / (rm + height), dt)
    _, rn = earth.radii(lat)
    lon = lon0 + _cumtrapz(vel[:, 0] / ((rn + height) * np.cos(lat)), dt)
    return lat, lon, height
