"""WGS-84 earth model: ellipsoid, radii of curvature, normal gravity, earth and transport rates, and the
conversions between geodetic (LLH), earth-centred earth-fixed (ECEF) and local east-north-up (ENU).

Shared with ``firmware_sim`` (a deliberate exception to the layering, for this pure-math module only) so
the simulated truth and the INS live on one and the same earth.

Angles in radians, lengths in metres, heights above the ellipsoid. Every function takes numpy arrays
(or scalars) and broadcasts; vectors are the last axis (``(..., 3)``), matrices the last two.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

A = 6378137.0  # semi-major axis (m)
F = 1.0 / 298.257223563  # flattening
B = A * (1.0 - F)  # semi-minor axis (m)
E2 = F * (2.0 - F)  # first eccentricity squared
EP2 = E2 / (1.0 - E2)  # second eccentricity squared
OMEGA_E = 7.292115e-5  # earth rotation rate (rad/s)
GM = 3.986004418e14  # gravitational constant times earth mass (m^3/s^2)
GAMMA_E = 9.7803253359  # normal gravity at the equator (m/s^2)
GAMMA_P = 9.8321849378  # normal gravity at the poles (m/s^2)
_K_SOMIGLIANA = B * GAMMA_P / (A * GAMMA_E) - 1.0
_M = OMEGA_E**2 * A**2 * B / GM

Array = NDArray[np.float64]
# a height, added to a radius as it comes: a real number or an array of them (``ArrayLike`` would also
# admit strings, which ``+`` does not take)
Height = float | np.floating[Any] | np.integer[Any] | NDArray[np.floating[Any] | np.integer[Any]]


def radii(lat: ArrayLike) -> tuple[Array, Array]:
    """Meridian (north-south) radius RM and prime-vertical (east-west) radius RN (m) at latitude ``lat``."""
    s2 = np.sin(lat) ** 2
    w = np.sqrt(1.0 - E2 * s2)
    return A * (1.0 - E2) / w**3, A / w


def gravity(lat: ArrayLike, height: ArrayLike) -> Array:
    """Magnitude of normal gravity (m/s^2, gravitation plus centrifugal, pointing down along the
    ellipsoid normal): Somigliana's formula on the ellipsoid with the WGS-84 second-order height term.

    The small north component that normal gravity gains above the ellipsoid (under 1e-8 g per metre) is
    left out; INS and simulation both use this vector, ``[0, 0, -gravity]`` in ENU.
    """
    s2 = np.sin(lat) ** 2
    g0 = GAMMA_E * (1.0 + _K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)
    h = np.asarray(height, dtype=float)
    return g0 * (1.0 - 2.0 / A * (1.0 + F + _M - 2.0 * F * s2) * h + 3.0 / A**2 * h**2)


def earth_rate_enu(lat: ArrayLike) -> Array:
    """Earth rotation rate seen in ENU, omega_ie^n = [0, Omega cos(lat), Omega sin(lat)] (rad/s)."""
    lat = np.asarray(lat, dtype=float)
    return np.stack([np.zeros_like(lat), OMEGA_E * np.cos(lat), OMEGA_E * np.sin(lat)], axis=-1)


def transport_rate_enu(lat: ArrayLike, height: Height, vel_enu: ArrayLike) -> Array:
    """Rotation rate of the ENU frame over the earth while moving at ``vel_enu`` (m/s), omega_en^n (rad/s):
    [-vn / (RM + h), ve / (RN + h), ve tan(lat) / (RN + h)]."""
    v = np.asarray(vel_enu, dtype=float)
    rm, rn = radii(lat)
    ve, vn = v[..., 0], v[..., 1]
    return np.stack([-vn / (rm + height), ve / (rn + height), ve * np.tan(lat) / (rn + height)], axis=-1)


def llh_rates(lat: ArrayLike, height: Height, vel_enu: ArrayLike) -> Array:
    """Time derivatives [dlat/dt, dlon/dt, dh/dt] (rad/s, rad/s, m/s) of a point moving at ``vel_enu``."""
    v = np.asarray(vel_enu, dtype=float)
    rm, rn = radii(lat)
    return np.stack([v[..., 1] / (rm + height), v[..., 0] / ((rn + height) * np.cos(lat)), v[..., 2]],
                    axis=-1)


def llh_to_ecef(lat: ArrayLike, lon: ArrayLike, height: Height) -> Array:
    """ECEF position (m, ``(..., 3)``) of geodetic latitude, longitude (rad) and height (m)."""
    _, rn = radii(lat)
    cl = np.cos(lat)
    return np.stack([(rn + height) * cl * np.cos(lon), (rn + height) * cl * np.sin(lon),
                     (rn * (1.0 - E2) + height) * np.sin(lat)], axis=-1)


def ecef_to_llh(xyz: ArrayLike) -> tuple[Array, Array, Array]:
    """Geodetic latitude, longitude (rad) and height (m) of ECEF points (``(..., 3)``, m).

    Heikkinen's closed form: exact (no iteration), valid everywhere but the earth's centre.
    """
    p3 = np.asarray(xyz, dtype=float)
    x, y, z = p3[..., 0], p3[..., 1], p3[..., 2]
    p = np.hypot(x, y)
    ff = 54.0 * B**2 * z**2
    g = p**2 + (1.0 - E2) * z**2 - E2 * (A**2 - B**2)
    c = E2**2 * ff * p**2 / g**3
    s = np.cbrt(1.0 + c + np.sqrt(c**2 + 2.0 * c))
    k = s + 1.0 + 1.0 / s
    pp = ff / (3.0 * k**2 * g**2)
    q = np.sqrt(1.0 + 2.0 * E2**2 * pp)
    r0 = -pp * E2 * p / (1.0 + q) + np.sqrt(
        np.maximum(0.5 * A**2 * (1.0 + 1.0 / q) - pp * (1.0 - E2) * z**2 / (q * (1.0 + q)) - 0.5 * pp * p**2,
                   0.0))
    u = np.hypot(p - E2 * r0, z)
    v = np.sqrt((p - E2 * r0) ** 2 + (1.0 - E2) * z**2)
    z0 = B**2 * z / (A * v)
    return np.arctan2(z + EP2 * z0, p), np.arctan2(y, x), u * (1.0 - B**2 / (A * v))


def ecef_to_enu_matrix(lat: ArrayLike, lon: ArrayLike) -> Array:
    """Rotation C_e^n (``(..., 3, 3)``): ENU components = C_e^n @ ECEF components. Its rows are the east,
    north and up unit vectors in ECEF; its transpose is C_n^e."""
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    zero = np.zeros_like(sl * so)
    return np.stack([np.stack([-so + zero, co + zero, zero], axis=-1),
                     np.stack([-sl * co, -sl * so, cl + zero], axis=-1),
                     np.stack([cl * co, cl * so, sl + zero], axis=-1)], axis=-2)


def ecef_to_enu(xyz: ArrayLike, lat0: float, lon0: float, h0: float) -> Array:
    """Local ENU coordinates (m) of ECEF points relative to the origin ``lat0, lon0, h0``."""
    d = np.asarray(xyz, dtype=float) - llh_to_ecef(lat0, lon0, h0)
    return d @ ecef_to_enu_matrix(lat0, lon0).T


def enu_to_ecef(enu: ArrayLike, lat0: float, lon0: float, h0: float) -> Array:
    """ECEF points (m) of local ENU coordinates relative to the origin ``lat0, lon0, h0``."""
    return np.asarray(enu, dtype=float) @ ecef_to_enu_matrix(lat0, lon0) + llh_to_ecef(lat0, lon0, h0)


def llh_to_enu(lat: ArrayLike, lon: ArrayLike, height: Height, lat0: float, lon0: float,
               h0: float) -> Array:
    """Local ENU coordinates (m) of geodetic points relative to the origin ``lat0, lon0, h0``."""
    return ecef_to_enu(llh_to_ecef(lat, lon, height), lat0, lon0, h0)


def enu_to_llh(enu: ArrayLike, lat0: float, lon0: float, h0: float) -> tuple[Array, Array, Array]:
    """Geodetic latitude, longitude (rad) and height (m) of local ENU coordinates."""
    return ecef_to_llh(enu_to_ecef(enu, lat0, lon0, h0))
