"""The attitude convention every part of navhil shares: what ``roll``, ``pitch`` and ``heading`` of a
``SolutionFrame`` mean, as a rotation.

The body is x forward, y left, z up; the navigation frame east, north, up. Roll is positive right side
down, pitch positive nose up, heading clockwise from true north; yaw = pi/2 - heading is the same angle
counter-clockwise from east. The body-to-navigation rotation is C_b^n = Rz(yaw) Ry(-pitch) Rx(roll).
Quaternions are (x, y, z, w), as Foxglove's ``Quaternion`` holds them. Everything takes numbers or numpy
arrays of them (the simulator's truth is a whole drive at once).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def yaw(heading: Any) -> Any:
    """Yaw (counter-clockwise from east) of a heading (clockwise from north), rad."""
    return 0.5 * math.pi - heading


def heading(yaw_: ArrayLike) -> Any:
    """Heading in [0, 2 pi) of a yaw, rad."""
    return np.mod(0.5 * np.pi - np.asarray(yaw_, dtype=np.float64), 2 * np.pi)


def dcm(roll: ArrayLike, pitch: ArrayLike, yaw_: ArrayLike) -> Array:
    """C_b^n (``(..., 3, 3)``) of roll, pitch and yaw (rad)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw_), np.sin(yaw_)
    return np.stack([
        np.stack([cy * cp, -sy * cr - cy * sp * sr, sy * sr - cy * sp * cr], axis=-1),
        np.stack([sy * cp, cy * cr - sy * sp * sr, -cy * sr - sy * sp * cr], axis=-1),
        np.stack([sp, cp * sr, cp * cr], axis=-1),
    ], axis=-2)


@njit(cache=True)
def euler(c: Array) -> tuple[float, float, float]:
    """(roll, pitch, heading) of one C_b^n; heading in [0, 2 pi). Compiled (numba), so the fusion's
    kernels call it too: one convention, one piece of code (the same libm functions as ``math``)."""
    pitch = math.asin(max(-1.0, min(1.0, c[2, 0])))
    roll = math.atan2(c[2, 1], c[2, 2])
    head = (0.5 * math.pi - math.atan2(c[1, 0], c[0, 0])) % (2 * math.pi)
    return roll, pitch, head


def quaternion(roll: float, pitch: float, heading_: float) -> tuple[float, float, float, float]:
    """C_b^n of roll, pitch and heading as a quaternion (x, y, z, w)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(-pitch / 2), math.sin(-pitch / 2)
    y = 0.5 * math.pi - heading_
    cy, sy = math.cos(y / 2), math.sin(y / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def from_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """(roll, pitch, heading) back from ``quaternion``'s output."""
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = -math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw_ = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, (0.5 * math.pi - yaw_) % (2 * math.pi)
