"""Safety limits applied on top of any control law (pure functions). World frame NED, metres, radians."""

from __future__ import annotations

import math

from services.geometry import wrap_pi


def clamp_speed(vx_m_s: float, vy_m_s: float, max_speed_m_s: float) -> tuple[float, float]:
    """The horizontal velocity scaled down to at most ``max_speed_m_s``, direction kept.

    Exactly at most: scaling by max / speed lands 1 ulp above the limit in a few per cent of directions
    (3.0000000000000004 for 3.0, which a gateway with the same limit refuses); the components are then
    stepped toward zero by an ulp until math.hypot of them is within the limit (one or two steps)."""
    speed = math.hypot(vx_m_s, vy_m_s)
    if speed <= max_speed_m_s or speed == 0.0:
        return vx_m_s, vy_m_s
    if not max_speed_m_s > 0.0:
        return 0.0, 0.0
    k = max_speed_m_s / speed
    vx, vy = vx_m_s * k, vy_m_s * k
    while math.hypot(vx, vy) > max_speed_m_s:
        vx, vy = math.nextafter(vx, 0.0), math.nextafter(vy, 0.0)
    return vx, vy


def remove_approach(vx_m_s: float, vy_m_s: float, bearing_rad: float) -> tuple[float, float]:
    """The velocity without its component toward ``bearing_rad`` (NED bearing of the target), if positive."""
    ux, uy = math.cos(bearing_rad), math.sin(bearing_rad)
    toward = vx_m_s * ux + vy_m_s * uy
    if toward <= 0.0:
        return vx_m_s, vy_m_s
    return vx_m_s - toward * ux, vy_m_s - toward * uy


def push_out_of_bubble(x_m: float, y_m: float, target_x_m: float, target_y_m: float, min_distance_m: float) -> tuple[float, float]:
    """A position setpoint moved radially to at least ``min_distance_m`` from the target (unchanged if outside)."""
    dx, dy = x_m - target_x_m, y_m - target_y_m
    r = math.hypot(dx, dy)
    if r >= min_distance_m:
        return x_m, y_m
    if r < 1e-9:
        return x_m, y_m  # direction unknown: the velocity bubble and the hover logic handle it
    k = min_distance_m / r
    return target_x_m + dx * k, target_y_m + dy * k


def clamp_to_circle(x_m: float, y_m: float, cx_m: float, cy_m: float, radius_m: float) -> tuple[float, float]:
    """A position setpoint pulled back inside the geofence circle."""
    dx, dy = x_m - cx_m, y_m - cy_m
    r = math.hypot(dx, dy)
    if r <= radius_m:
        return x_m, y_m
    k = radius_m / r
    return cx_m + dx * k, cy_m + dy * k


def limit_yaw_step(prev_yaw_rad: float, wanted_yaw_rad: float, max_step_rad: float) -> float:
    """The yaw setpoint moved from ``prev`` toward ``wanted`` by at most ``max_step_rad`` (shortest way)."""
    delta = wrap_pi(wanted_yaw_rad - prev_yaw_rad)
    if abs(delta) <= max_step_rad:
        return wrap_pi(wanted_yaw_rad)
    return wrap_pi(prev_yaw_rad + math.copysign(max_step_rad, delta))


def geofence_violation(x_m: float, y_m: float, z_m: float, center_xy_m: tuple[float, float], radius_m: float, floor_m: float | None, ceiling_m: float) -> str | None:
    """Why (x, y, z) NED lies outside the fence (horizontal circle, height floor and ceiling), or None.

    Height = -z. ``floor_m`` None: the floor is not checked (before the take-off is done).
    """
    r = math.hypot(x_m - center_xy_m[0], y_m - center_xy_m[1])
    if r > radius_m:
        return f"geofence: {r:.2f} m from the take-off point > radius {radius_m:g} m"
    height = -z_m
    if height > ceiling_m:
        return f"geofence: height {height:.2f} m > ceiling {ceiling_m:g} m"
    if floor_m is not None and height < floor_m:
        return f"geofence: height {height:.2f} m < floor {floor_m:g} m"
    return None


def closing_speed_limit_m_s(gap_m: float, brake_m_s2: float, reaction_s: float) -> float:
    """The largest closing speed (m/s, + = the planar range shrinks) from which the drone can still stop
    before the bubble: ``gap_m`` = measured planar range - min_distance_m. Braking at ``brake_m_s2`` after
    ``reaction_s`` of delay; inside the bubble (gap < 0) a negative limit: move apart at -gap / reaction_s."""
    if gap_m < 0.0:
        return gap_m / max(reaction_s, 1e-3)
    ar = brake_m_s2 * reaction_s
    return -ar + math.sqrt(ar * ar + 2.0 * brake_m_s2 * gap_m)


def limit_closing(
    vx_m_s: float, vy_m_s: float, bearing_rad: float, range_m: float, target_toward_m_s: float,
    min_distance_m: float, brake_m_s2: float, reaction_s: float, drone_toward_m_s: float | None = None,
    overdrive: float = 4.0,
) -> tuple[float, float]:
    """The commanded velocity with its component toward the target (NED ``bearing_rad``) cut so that the
    closing speed (drone toward the target + the target's own ``target_toward_m_s`` toward the drone, m/s)
    stays within closing_speed_limit_m_s of the measured planar ``range_m``. A target walking into the
    drone makes it back away; inside the bubble it always backs away. ``drone_toward_m_s``: the drone's
    ACTUAL velocity toward the target; when the actual closing already exceeds the limit, the command
    asks ``overdrive`` times the excess more (the vehicle's velocity loop brakes in proportion to the
    error, so asking more brakes harder)."""
    ux, uy = math.cos(bearing_rad), math.sin(bearing_rad)
    c_max = closing_speed_limit_m_s(range_m - min_distance_m, brake_m_s2, reaction_s)
    allowed = c_max - target_toward_m_s
    if drone_toward_m_s is not None:
        excess = drone_toward_m_s + target_toward_m_s - c_max
        if excess > 0.0:
            allowed -= overdrive * excess
    toward = vx_m_s * ux + vy_m_s * uy
    if toward <= allowed:
        return vx_m_s, vy_m_s
    cut = toward - allowed
    return vx_m_s - cut * ux, vy_m_s - cut * uy
