"""Geometry of the two-antenna array: where the tag is in the antenna frame, and what angle the array reads.

Frames: world NED; body FRD, attitude quaternion (w, x, y, z) rotating body into world; antenna frame =
body frame turned by ``antenna_yaw_offset_rad`` about body z (x out of the antenna face, y along the
baseline to the right, z down). A horizontal baseline along y reads the angle in the plane containing the
baseline: aoa = asin(y / r) = asin(cos(el) sin(az)); roll and pitch of the body tilt it. Pure numpy.
"""

from __future__ import annotations

import math

import numpy as np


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


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the ZYX (yaw, pitch, roll) Euler angles, body FRD -> world NED."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def to_antenna_frame(antenna_pos_ned, body_q, target_pos_ned, antenna_yaw_offset_rad: float = 0.0) -> np.ndarray:
    """The tag's position relative to the antenna (m), in the antenna frame (x out of the face, y right, z down)."""
    d_world = np.asarray(target_pos_ned, dtype=float) - np.asarray(antenna_pos_ned, dtype=float)
    d_body = quat_to_matrix(body_q).T @ d_world
    if antenna_yaw_offset_rad:
        c, s = math.cos(antenna_yaw_offset_rad), math.sin(antenna_yaw_offset_rad)
        d_body = np.array([c * d_body[0] + s * d_body[1], -s * d_body[0] + c * d_body[1], d_body[2]])
    return d_body


def azimuth_elevation(d_ant: np.ndarray) -> tuple[float, float]:
    """(azimuth rad, + clockwise / right, 0 ahead; elevation rad, + up) of a vector in the antenna frame."""
    x, y, z = float(d_ant[0]), float(d_ant[1]), float(d_ant[2])
    return math.atan2(y, x), math.atan2(-z, math.hypot(x, y))


def baseline_angle(d_ant: np.ndarray) -> float:
    """The angle a baseline along antenna y reads (rad): asin(y / r) = asin(cos(el) sin(az)); 0 if r = 0."""
    r = float(np.linalg.norm(d_ant))
    if r == 0.0:
        return 0.0
    return math.asin(max(-1.0, min(1.0, float(d_ant[1]) / r)))
