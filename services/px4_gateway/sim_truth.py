"""A simulator's ground truth on the MAVLink link -> TruthPose on vehicle/sim_truth (pure: messages in, samples out).

SIMULATION ONLY. PX4 SITL (SIH) sends its ground truth as HIL_STATE_QUATERNION when asked
(MAV_CMD_SET_MESSAGE_INTERVAL, message 115; PX4 src/modules/mavlink/streams/HIL_STATE_QUATERNION.hpp):
lat / lon (degE7) / alt (mm AMSL) from vehicle_global_position_groundtruth, the attitude quaternion from
vehicle_attitude_groundtruth, vx / vy / vz (cm/s, NED) from vehicle_local_position_groundtruth. A real vehicle
has no ground truth: the gateway asks for it only with its `sim_truth` setting.

The position is put into the frame the follower flies in, PX4's *estimate's* local NED frame, by projecting
lat / lon about the estimator's origin (GPS_GLOBAL_ORIGIN: vehicle_local_position.ref_lat / ref_lon / ref_alt)
with PX4's own map projection (src/lib/geo/geo.cpp ``MapProjection::project``: azimuthal equidistant, earth
radius 6371000 m) and z = -(alt - ref_alt), as PX4 itself relates its global and local positions. Truth minus
estimate is then the estimate's error, not the offset between the simulator's and the estimator's origins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas.truth import TruthPose
from services.geometry import euler_from_quat, wrap_pi

PX4_EARTH_RADIUS_M = 6_371_000.0  # PX4 CONSTANTS_RADIUS_OF_EARTH (geo.h)
SIM_TRUTH_BODY = "px4-groundtruth"


@dataclass(frozen=True)
class GlobalOrigin:
    """The estimator's local-frame origin: lat, lon (deg), alt (m AMSL)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


def origin_from_msg(msg) -> GlobalOrigin | None:
    """GPS_GLOBAL_ORIGIN (latitude / longitude degE7, altitude mm) -> GlobalOrigin; None if not finite."""
    o = GlobalOrigin(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
    return o if all(math.isfinite(v) for v in (o.lat_deg, o.lon_deg, o.alt_m)) else None


def project_ned(origin: GlobalOrigin, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """(x north, y east, z down) m of a global point in the local NED frame about ``origin``: PX4's
    MapProjection::project (azimuthal equidistant) and z = -(alt - ref_alt)."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    lat0, lon0 = math.radians(origin.lat_deg), math.radians(origin.lon_deg)
    sin_lat, cos_lat = math.sin(lat), math.cos(lat)
    s0, c0 = math.sin(lat0), math.cos(lat0)
    cos_d = math.cos(lon - lon0)
    arg = max(-1.0, min(1.0, s0 * sin_lat + c0 * cos_lat * cos_d))
    c = math.acos(arg)
    k = c / math.sin(c) if abs(c) > 0 else 1.0
    x = k * (c0 * sin_lat - s0 * cos_lat * cos_d) * PX4_EARTH_RADIUS_M
    y = k * cos_lat * math.sin(lon - lon0) * PX4_EARTH_RADIUS_M
    return x, y, -(alt_m - origin.alt_m)


def truth_from_hil_state(msg, origin: GlobalOrigin, stamp: float) -> TruthPose | None:
    """HIL_STATE_QUATERNION -> TruthPose in the estimate's local NED frame, or None for a message without a
    position (PX4 sends zeros before the simulator's global position exists) or a quaternion that is not one."""
    if msg.lat == 0 and msg.lon == 0:
        return None
    q = tuple(float(c) for c in msg.attitude_quaternion)
    n = math.sqrt(sum(c * c for c in q))
    if not math.isfinite(n) or n < 0.5:
        return None
    q = tuple(c / n for c in q)
    x, y, z = project_ned(origin, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
    _, _, yaw = euler_from_quat(q)
    return TruthPose(stamp=max(0.0, stamp), x_m=x, y_m=y, z_m=z, q=q, yaw_rad=wrap_pi(yaw), vx_m_s=msg.vx * 0.01,
                     vy_m_s=msg.vy * 0.01, vz_m_s=msg.vz * 0.01, body=SIM_TRUTH_BODY)


class SimTruthAssembler:
    """Keeps the newest origin; turns each HIL_STATE_QUATERNION into a TruthPose once the origin is known."""

    def __init__(self) -> None:
        self.origin: GlobalOrigin | None = None
        self.origins = 0  # GPS_GLOBAL_ORIGIN messages taken (PX4 resends on an origin reset)
        self.received = 0
        self.published = 0
        self.without_origin = 0  # truths dropped: no origin yet

    def on_message(self, msg, now: float) -> TruthPose | None:
        kind = msg.get_type()
        if kind == "GPS_GLOBAL_ORIGIN":
            o = origin_from_msg(msg)
            if o is not None:
                self.origin = o
                self.origins += 1
            return None
        if kind != "HIL_STATE_QUATERNION":
            return None
        self.received += 1
        if self.origin is None:
            self.without_origin += 1
            return None
        tp = truth_from_hil_state(msg, self.origin, now)
        if tp is not None:
            self.published += 1
        return tp

    def health(self) -> dict:
        o = self.origin
        return {"received": self.received, "published": self.published, "without_origin": self.without_origin,
                "origins": self.origins, "origin": None if o is None else [round(o.lat_deg, 7), round(o.lon_deg, 7), round(o.alt_m, 3)]}
