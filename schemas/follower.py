"""follower/*: the follower's status and the operator's requests to it."""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

from schemas.base import Message

ControlAction = Literal["start", "hold", "land"]
# the follower's mission modes (services/follower/mission.py holds the transitions between them)
FollowerMode = Literal["idle", "arming", "takeoff", "follow", "hover", "landing", "done", "pilot", "hold"]


class FollowerStatus(Message, frozen=True, kw_only=True):
    """Every intermediate quantity of the follower's last step (10 Hz). Null: not available now."""

    TYPE_NAME = "FollowerStatus"
    VERSION = 2

    mode: Annotated[FollowerMode, msgspec.Meta(description="mission mode: idle, arming (stream, offboard, arm), takeoff, follow, hover (UWB, vehicle state or geofence lost), landing, done, pilot (the pilot took over), hold (operator)")]
    controller: Annotated[str, msgspec.Meta(max_length=32, description="control law: paper or uwbf")] = "paper"
    config: Annotated[str, msgspec.Meta(max_length=64, description="configuration preset")] = ""
    planar_range_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="planar range rho* from the latest measurement's slant range (paper eq. 3, after the law's calibration), m")] | None = None
    control_range_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="planar range the law controlled on, m: the measured rho* (paper law), the tracker's predicted distance (uwbf law)")] | None = None
    range_error_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="d = control_range_m - following distance, m (+: too far)")] | None = None
    aoa_rad: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="AoA of the latest measurement after mounting, rad, body FRD, + clockwise")] | None = None
    theta_rad: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="bearing the law commanded along (its heading setpoint), rad, NED: yaw + AoA (paper eq. 8)")] | None = None
    target_x_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="target estimate north, m, world NED")] | None = None
    target_y_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="target estimate east, m, world NED")] | None = None
    target_cov_m2: Annotated[tuple[float, float, float], msgspec.Meta(description="target covariance (xx, xy, yy), m^2")] | None = None
    target_vx_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="target velocity estimate north, m/s")] | None = None
    target_vy_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="target velocity estimate east, m/s")] | None = None
    speed_cmd_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="V_s, the law's commanded speed along theta_rad (paper eq. 6), m/s (+: along theta)")] | None = None
    vx_cmd_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="commanded velocity north, m/s, NED")] | None = None
    vy_cmd_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="commanded velocity east, m/s, NED")] | None = None
    yaw_cmd_rad: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="commanded heading, rad, NED")] | None = None
    z_cmd_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="commanded z (down), m, NED")] | None = None
    integral_speed_m_s: Annotated[float, msgspec.Meta(ge=0.0, le=1e9, description="magnitude of the law's integral terms' contribution to the commanded velocity, m/s")] | None = None
    integral_sum_m: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="the paper law's integral state I_k (sum of the range errors), m; null: a law without one")] | None = None
    measurement_age_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="now - stamp of the latest valid UWB sample, s")] | None = None
    vehicle_age_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="now - stamp of the latest vehicle state, s")] | None = None
    reason: Annotated[str, msgspec.Meta(max_length=256, description="why the last transition happened")] = ""
    rejected_inputs: Annotated[int, msgspec.Meta(ge=0, description="inputs rejected as non-finite or absurd, count")] = 0
    control_id: Annotated[int, msgspec.Meta(ge=0, description="id of the latest FollowerControl the follower handled (its acknowledgement)")] | None = None
    control_result: Annotated[str, msgspec.Meta(max_length=128, description="what the follower did with that request: accepted: ..., ignored: ..., refused: ...")] = ""
    guard: Annotated[str, msgspec.Meta(max_length=16, description="separation guard (services/follower/guard.py): clear (the law's command), approach (approach shaping), brake, retreat (backing away), outrun (even a full-speed retreat cannot keep min_distance_m: the target closes faster than the drone can retreat or reverse; full-speed retreat); null: not following")] | None = None
    closing_speed_m_s: Annotated[float, msgspec.Meta(ge=-1e9, le=1e9, description="closing speed on the line of sight the guard used: drone toward the target + target toward the drone, m/s (+: the range shrinks)")] | None = None
    time_to_contact_s: Annotated[float, msgspec.Meta(ge=0.0, le=1e9, description="gap to min_distance_m / closing speed, s; 0 inside the bubble; null: not closing")] | None = None
    peer_distance_m: Annotated[float, msgspec.Meta(ge=0.0, le=1e9, description="horizontal distance to the nearest other vehicle with a fresh state, m; null: no peers (or the peer guard is off)")] | None = None
    peer_guard: Annotated[str, msgspec.Meta(max_length=128, description="drone-to-drone guard (services/follower/peers.py): clear (the command kept), or what it did and for which vehicle (brake, retreat); null: off or not following")] | None = None


class FollowerControl(Message, frozen=True, kw_only=True):
    """An operator's request: start (arm, take off, follow), hold (stop following, hover), land."""

    TYPE_NAME = "FollowerControl"
    VERSION = 1

    action: Annotated[ControlAction, msgspec.Meta(description="start | hold | land")]
    source: Annotated[str, msgspec.Meta(max_length=32, description="who asked")] = "operator"
    id: Annotated[int, msgspec.Meta(ge=0, description="request id, echoed in FollowerStatus.control_id; null: no acknowledgement wanted")] | None = None
