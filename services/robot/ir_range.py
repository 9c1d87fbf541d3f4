"""What an IR reading says about where a surface is: the calibration's distance, and the point it puts in a frame.

Shared by the learner's sensed-wall grid (``services/somq/freespace.py``) and the odometry's wall-line corrections
(``services/wall_lines.py``). Pure numpy.
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np

from khepera.services.robot import constants as K

_TABLE_V, _TABLE_D = K.IR_TABLE[::-1, 0], K.IR_TABLE[::-1, 1] / 1000.0  # readings rising
_MOUNT_X, _MOUNT_Y = K.SENSOR_POSES_MM[:, 0] / 1000.0, K.SENSOR_POSES_MM[:, 1] / 1000.0  # [m] body frame
_MOUNT_ANGLE = np.radians(K.SENSOR_POSES_MM[:, 2])
_V, _D = [float(v) for v in _TABLE_V], [float(d) for d in _TABLE_D]  # the same table as plain floats (one reading)
_MOUNTS = [(float(x), float(y), float(a)) for x, y, a in zip(_MOUNT_X, _MOUNT_Y, _MOUNT_ANGLE)]


def reading_range(values, level: float) -> np.ndarray:
    """[m] distance along each sensor's axis that the calibration gives its reading; nan below ``level``."""
    v = np.asarray(values, dtype=float)
    return np.where(v >= level, np.interp(v, _TABLE_V, _TABLE_D), np.nan)


def sensor_points(x: float, y: float, theta: float, distances) -> np.ndarray:
    """(8, 2) points where each sensor sees a surface ``distances`` [m] along its axis, the robot at (x, y, theta);
    nan rows where the distance is nan."""
    d = np.asarray(distances, dtype=float)
    c, s = math.cos(theta), math.sin(theta)
    ang = theta + _MOUNT_ANGLE
    ox, oy = x + c * _MOUNT_X - s * _MOUNT_Y, y + s * _MOUNT_X + c * _MOUNT_Y
    return np.stack([ox + d * np.cos(ang), oy + d * np.sin(ang)], axis=1)


def reading_distance(value: float) -> float:
    """``reading_range`` of one reading, without the level: [m] along the sensor's axis (clamped to the table)."""
    k = bisect_right(_V, value)
    if k <= 0:
        return _D[0]
    if k >= len(_V):
        return _D[-1]
    v0, v1 = _V[k - 1], _V[k]
    return _D[k - 1] + (_D[k] - _D[k - 1]) * (value - v0) / (v1 - v0)


def sensor_point(x: float, y: float, theta: float, sensor: int, distance: float) -> tuple[float, float]:
    """``sensor_points`` of one sensor: where it sees a surface ``distance`` [m] along its axis."""
    mx, my, mount = _MOUNTS[sensor]
    c, s = math.cos(theta), math.sin(theta)
    a = theta + mount
    return x + c * mx - s * my + distance * math.cos(a), y + s * mx + c * my + distance * math.sin(a)
