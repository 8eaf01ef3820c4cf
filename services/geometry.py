"""Angles, attitude and the paper's range geometry: the one place for the maths every part shares.

Frames: world = local NED (x north, y east, z down); body = FRD; attitude quaternion (w, x, y, z) rotating
body FRD into world NED; Euler angles ZYX (yaw, then pitch, then roll). Angles in rad; yaw 0 north,
+ clockwise seen from above. Pure: no I/O, no state.
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi

Quaternion = tuple[float, float, float, float]


def wrap_pi(angle_rad: float) -> float:
    """``angle_rad`` wrapped into (-pi, pi], rad."""
    w = math.fmod(angle_rad + math.pi, TWO_PI)
    if w <= 0.0:
        w += TWO_PI
    return w - math.pi


def angle_difference_rad(difference_rad: float) -> float:
    """An angle difference reduced to [-pi, pi], rad (IEEE remainder: exact, symmetric; for innovations, where the
    sign at exactly +-pi does not matter and the rounding of ``wrap_pi``'s shift would)."""
    return math.remainder(difference_rad, TWO_PI)


def wrap_pi_array(angle_rad) -> np.ndarray:
    """Element-wise ``wrap_pi`` of an array of angles, rad, into (-pi, pi]."""
    return -((-np.asarray(angle_rad, float) + math.pi) % TWO_PI - math.pi)


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quaternion:
    """(w, x, y, z) of the ZYX Euler angles: the rotation body FRD -> world NED."""
    cr, sr = math.cos(roll_rad * 0.5), math.sin(roll_rad * 0.5)
    cp, sp = math.cos(pitch_rad * 0.5), math.sin(pitch_rad * 0.5)
    cy, sy = math.cos(yaw_rad * 0.5), math.sin(yaw_rad * 0.5)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: Quaternion) -> tuple[float, float, float]:
    """(roll, pitch, yaw), rad, ZYX, of a (w, x, y, z) quaternion body FRD -> world NED."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def antenna_height_above_tag_m(z_ned_m: float, antenna_height_m: float, tag_height_m: float) -> float:
    """dh = (-z + h_d) - h_t: the UWB antenna's height above the tag, m (paper eq. 3's vertical leg).

    z_ned_m: the drone's position down, m, NED (origin on the ground); antenna_height_m: antenna above the
    flight controller, m; tag_height_m: tag above the ground, m.
    """
    return (-z_ned_m + antenna_height_m) - tag_height_m


def planar_range_m(slant_range_m: float, dh_m: float) -> float | None:
    """Paper eq. 3: the planar range rho* = sqrt(rho^2 - dh^2), m; None when rho <= |dh| (no planar solution:
    the tag is (nearly) straight below or above the antenna, or the range is short by noise)."""
    if slant_range_m <= abs(dh_m):
        return None
    return math.sqrt(slant_range_m * slant_range_m - dh_m * dh_m)
