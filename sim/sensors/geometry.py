"""Geometry of the two-antenna array: where the tag is in the antenna frame, and what angle the array reads.

Frames: world NED; body FRD, attitude quaternion (w, x, y, z) rotating body into world; antenna frame =
body frame turned by ``antenna_yaw_offset_rad`` about body z (x out of the antenna face, y along the
baseline to the right, z down). A horizontal baseline along y reads the angle in the plane containing the
baseline: aoa = asin(y / r) = asin(cos(el) sin(az)); roll and pitch of the body tilt it. Pure numpy.
"""

from __future__ import annotations

import math

import numpy as np

from services.geometry import quat_from_euler  # the one (w, x, y, z) of ZYX Euler angles; re-exported for the tests


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix (3x3) of the unit quaternion (w, x, y, z): v_world = R @ v_body."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError("quaternion must be finite and non-zero")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def to_antenna_frame(antenna_pos_ned, body_q, target_pos_ned, antenna_yaw_offset_rad: float = 0.0) -> np.ndarray:
    """The tag's position relative to the antenna (m), in the antenna frame (x out of the face, y right, z down)."""
    return np.array(antenna_frame_xyz(antenna_pos_ned, body_q, target_pos_ned, antenna_yaw_offset_rad))


def antenna_frame_xyz(antenna_pos_ned, body_q, target_pos_ned, antenna_yaw_offset_rad: float = 0.0) -> tuple[float, float, float]:
    """``to_antenna_frame`` in plain floats (the sensor's hot path: no numpy temporaries)."""
    dx = float(target_pos_ned[0]) - float(antenna_pos_ned[0])
    dy = float(target_pos_ned[1]) - float(antenna_pos_ned[1])
    dz = float(target_pos_ned[2]) - float(antenna_pos_ned[2])
    w, x, y, z = body_q
    w, x, y, z = float(w), float(x), float(y), float(z)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError("quaternion must be finite and non-zero")
    w, x, y, z = w / n, x / n, y / n, z / n
    # body = R^T world (columns of R become rows)
    bx = (1 - 2 * (y * y + z * z)) * dx + 2 * (x * y + w * z) * dy + 2 * (x * z - w * y) * dz
    by = 2 * (x * y - w * z) * dx + (1 - 2 * (x * x + z * z)) * dy + 2 * (y * z + w * x) * dz
    bz = 2 * (x * z + w * y) * dx + 2 * (y * z - w * x) * dy + (1 - 2 * (x * x + y * y)) * dz
    if antenna_yaw_offset_rad:
        c, s = math.cos(antenna_yaw_offset_rad), math.sin(antenna_yaw_offset_rad)
        bx, by = c * bx + s * by, -s * bx + c * by
    return bx, by, bz


def azimuth_elevation(d_ant) -> tuple[float, float]:
    """(azimuth rad, + clockwise / right, 0 ahead; elevation rad, + up) of a vector in the antenna frame."""
    x, y, z = float(d_ant[0]), float(d_ant[1]), float(d_ant[2])
    return math.atan2(y, x), math.atan2(-z, math.hypot(x, y))


def baseline_angle(d_ant) -> float:
    """The angle a baseline along antenna y reads (rad): asin(y / r) = asin(cos(el) sin(az)); 0 if r = 0."""
    x, y, z = float(d_ant[0]), float(d_ant[1]), float(d_ant[2])
    r = math.sqrt(x * x + y * y + z * z)
    if r == 0.0:
        return 0.0
    return math.asin(max(-1.0, min(1.0, y / r)))


__all__ = ["antenna_frame_xyz", "azimuth_elevation", "baseline_angle", "quat_from_euler", "quat_to_matrix", "to_antenna_frame"]
