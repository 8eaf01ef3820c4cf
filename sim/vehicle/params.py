"""VehicleParams: every timing, gain and limit of the simulated PX4 multicopter, with units in the names.

Defaults reproduce the PX4 SIH quadrotor measured in shared/reference/px4-sih-response.md (main of Aug 2025,
default parameters). PX4's own parameter values live in ``px4`` (a dict, as PX4 names them); the model reads
them when it decides (COM_OF_LOSS_T, COM_OBL_RC_ACT, COM_DISARM_LAND, COM_DISARM_PRFLT, MPC_*), so a
PARAM_SET into ``VehicleModel.params`` takes effect at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

ESTIMATE_GRADES = ("mocap", "gps", "px4-sitl")  # px4-sitl: gps with the fit of sim/vehicle/px4_sitl_grade.py


def default_px4_params() -> dict[str, float | int]:
    """PX4 defaults that the model uses (names as in PX4), except COM_OBL_RC_ACT: the recommended 4 (Land)."""
    return {
        "COM_OF_LOSS_T": 1.0,  # s without a setpoint -> offboard lost
        # 0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm. PX4's default is 0;
        # the simulated vehicle is the deployment docs/deploy.md recommends (4: Land; indoors with no RC, 0 makes
        # real PX4 descend at up to 0.8 m/s in POSCTL and disarm on the ground 6.4 s after the loss)
        "COM_OBL_RC_ACT": 4,
        "COM_DISARM_LAND": 2.0,  # s after landing detected -> auto-disarm (<= 0: never)
        "COM_DISARM_PRFLT": 10.0,  # s armed on the ground without a take-off -> auto-disarm (<= 0: never)
        "COM_SPOOLUP_TIME": 1.0,  # s motor spool-up after arming
        "MPC_XY_P": 0.95,  # 1/s position gain
        "MPC_XY_VEL_P_ACC": 1.8,  # (m/s^2)/(m/s)
        "MPC_XY_VEL_I_ACC": 0.4,  # (m/s^2)/m
        "MPC_XY_VEL_D_ACC": 0.2,  # (m/s^2)/(m/s^2)
        "MPC_XY_VEL_MAX": 12.0,  # m/s
        "MPC_Z_P": 1.0,  # 1/s
        "MPC_Z_VEL_MAX_UP": 3.0,  # m/s
        "MPC_Z_VEL_MAX_DN": 1.5,  # m/s
        "MPC_TILTMAX_AIR": 45.0,  # deg
        "MPC_TKO_SPEED": 1.5,  # m/s (PX4's take-off speed; the measured climb is set by takeoff_climb_m_s)
        "MPC_LAND_SPEED": 0.7,  # m/s
        "MPC_LAND_CRWL": 0.3,  # m/s
        "MC_YAWRATE_MAX": 200.0,  # deg/s
        # estimate "mocap": the axes vision does not cover walk as with "gps" (bits 1 hor. pos, 2 vert. pos, 4 vel, 8 yaw)
        "EKF2_EV_CTRL": 15,
        "EKF2_HGT_REF": 3,  # height reference: 3 vision (0 baro, 1 GPS): anything else makes z walk
    }


# the vector fields: their length and axes
_VECTOR_FIELDS = {
    "initial_position_ned_m": (3, "north, east, down"),
    "gps_offset_ned_m": (3, "north, east, down"),
    "gps_position_sigma_m": (3, "x, y, z"),
    "gps_velocity_sigma_m_s": (2, "north, east"),
    "wind_ned_m_s": (2, "north, east"),
}


@dataclass
class VehicleParams:
    """The simulated vehicle's parameters. Frames: world NED, body FRD. Units in the names."""

    # --- PX4 parameters (the model reads them live) ---
    px4: dict[str, float | int] = field(default_factory=default_px4_params)

    # --- initial state ---
    initial_position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # ground (take-off point) below it
    initial_yaw_rad: float = 0.0
    preflight_checks_s: float = 0.0  # arming is denied before this time (SIH: ~3 s after boot)
    has_global_position: bool = True  # AUTO.LOITER (Hold) needs one

    # --- horizontal: PX4 velocity PID (gains in px4) against linear drag, attitude lag, dead time ---
    xy_delay_s: float = 0.148  # setpoint-to-response dead time (estimator + transport)
    pitch_tau_s: float = 0.21  # thrust-direction (tilt) first-order lag about the pitch axis (forward accel)
    roll_tau_s: float = 0.10  # ... about the roll axis (sideways accel)
    accel_gain: float = 1.89  # achieved / commanded horizontal acceleration (the SIH's thrust model)
    yaw_coupling_s: float = 0.78  # the thrust direction trails a yaw rotation by yaw rate x this
    # the fitted response: v' = accel_gain * a_cmd (lagged) - drag_per_s * v (+ airframe_drag_per_s * wind). The
    # tilt (and the wind's push) use the airframe's real linear drag: steady 4.8 deg pitch at 0.85 m/s on SIH
    drag_per_s: float = 2.18  # fitted damping of the horizontal response, (m/s^2)/(m/s)
    airframe_drag_per_s: float = 1.0  # the SIH airframe's linear drag, (m/s^2)/(m/s)
    xy_integral_max_m_s2: float = 5.0  # anti-windup bound of the velocity integral
    max_horizontal_accel_m_s2: float = 9.81  # also bounded by the tilt limit g tan(MPC_TILTMAX_AIR)

    # --- vertical: vz_sp = MPC_Z_P (z_sp - z) clamped to MPC_Z_VEL_MAX_UP/DN, a delay, a first-order inner loop ---
    z_p_per_s: float = 0.93  # effective position gain (PX4's MPC_Z_P acts on its estimate), 1/s
    z_setpoint_delay_s: float = 0.16  # dead time before a new z setpoint acts
    z_delay_s: float = 0.03  # delay inside the loop (vz_sp -> vz response)
    z_tau_up_s: float = 0.05  # inner lag while the vertical velocity goes up (more negative)
    z_tau_down_s: float = 0.035  # inner lag while it goes down
    # inner lag while a climb slows down: 0.53 s gives the table's 5 % upward overshoot but then t90 1.8 s
    # instead of 2.57 s; the SIH's overshoot is a slow creep past the setpoint (5 s in), so it is left neutral
    z_tau_end_climb_s: float = 0.035

    # --- yaw: rate_sp = yaw_p wrap(yaw_sp - yaw), limited; rate follows with a first-order lag ---
    yaw_delay_s: float = 0.1
    yaw_p_per_s: float = 2.95  # (rad/s)/rad
    yaw_rate_tau_s: float = 0.363  # gives damping ~0.5, natural frequency ~3 rad/s
    # the rate limit is px4["MC_YAWRATE_MAX"]

    # --- take-off (offboard, z setpoint above the ground) ---
    takeoff_detect_after_arm_s: float = 1.9  # "Takeoff detected", landed_state in_air
    liftoff_after_arm_s: float = 3.02  # the vehicle leaves the ground
    takeoff_climb_m_s: float = 0.64  # upward speed limit at lift-off ...
    takeoff_climb_decay_m_s2: float = 0.08  # ... easing off at this rate ...
    takeoff_climb_end_m_s: float = 0.33  # ... down to this
    takeoff_z_p_per_s: float = 0.61  # position gain during the take-off climb, 1/s
    takeoff_done_m: float = 0.02  # the take-off climb ends this close to its aim ...
    takeoff_overshoot_m: float = 0.12  # ... which is this far above the z setpoint (SIH: 10 cm overshoot)
    takeoff_min_height_m: float = 0.1  # a z setpoint at least this far above the ground asks for a take-off

    # --- landing (AUTO.LAND) and ground contact ---
    land_crawl_height_m: float = 0.55  # below this height AUTO.LAND descends at land_crawl_m_s
    land_crawl_m_s: float = 0.15
    land_detect_s: float = 4.8  # ground contact -> "Landing detected"
    posctl_descent_m_s: float = 0.75  # POSCTL without RC (throttle stick low): descends at this rate
    failsafe_latency_s: float = 0.05  # after COM_OF_LOSS_T until "Failsafe activated"

    # --- offboard stream (proof of life) ---
    stream_min_rate_hz: float = 2.0  # arming needs setpoints above this rate ...
    stream_window_s: float = 1.0  # ... during this window

    # --- estimate published on vehicle/state ---
    estimate: str = "mocap"  # "mocap" (mm white noise) | "gps" (slow random walk)
    mocap_position_sigma_m: float = 0.001
    mocap_velocity_sigma_m_s: float = 0.005
    mocap_yaw_sigma_rad: float = 0.002
    # gps: stationary std of the walk (x, y, z). Over a 12 s hover its std is 9-20 cm and 4 deg in yaw, as on the
    # SIH hover (11-21 cm, 4.4 deg); flight-long 14-29 cm (SIH: 12-34 cm); sample-to-sample 2.5-3.5 mm
    gps_position_sigma_m: tuple[float, float, float] = (0.15, 0.23, 0.3)
    gps_yaw_sigma_rad: float = math.radians(6.2)
    gps_walk_tau_s: float = 3.0  # correlation time of the walk
    gps_rate_tau_s: float = 1.0  # correlation time of its rate (keeps the sample jitter at millimetres)
    gps_jitter_m: float = 0.002  # white sample-to-sample noise
    # the walk's mean, estimate - truth, NED (z < 0: the estimate reads high; PX4 SITL's baro/GPS height does)
    gps_offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # the offset's sign drawn per vehicle (per seed): PX4 SITL's height read 0.41 m high in one session, 0.49 m low in another
    gps_offset_random_sign: bool = False
    # a horizontal velocity-estimate error the controller flies on (Gauss-Markov, std north/east, correlation time)
    gps_velocity_sigma_m_s: tuple[float, float] = (0.0, 0.0)
    gps_velocity_tau_s: float = 3.0
    # the heading walk's own correlation time (s); 0: the shared gps_walk_tau_s (the "gps" grade)
    gps_yaw_walk_tau_s: float = 0.0
    # a per-vehicle (per-seed) in-flight heading offset (PX4 SITL: EKF2 re-learns the magnetic declination in the
    # air): drawn once, N(mean, sigma) rad, and approached from lift-off with gps_yaw_offset_tau_s; off at sigma 0
    # and mean 0 (the "gps" grade: no draw, nothing changes)
    gps_yaw_offset_mean_rad: float = 0.0
    gps_yaw_offset_sigma_rad: float = 0.0
    gps_yaw_offset_tau_s: float = 20.0

    # --- take-off stall (PX4 SITL): with this probability per take-off, once the estimated height reaches
    # takeoff_stall_height_m the height estimate jumps up by takeoff_stall_bias_m (it then recovers with the walk)
    # and the climb is held to takeoff_stall_climb_m_s for takeoff_stall_s ---
    takeoff_stall_prob: float = 0.0
    takeoff_stall_height_m: float = 1.2
    takeoff_stall_bias_m: float = 0.45
    takeoff_stall_climb_m_s: float = 0.03
    takeoff_stall_s: float = 10.0

    # --- wind: a disturbance the velocity loop rejects (NED, m/s) ---
    wind_ned_m_s: tuple[float, float] = (0.0, 0.0)
    gust_sigma_m_s: float = 0.0
    gust_tau_s: float = 3.0

    # --- battery: linear drain while armed ---
    battery_start_frac: float = 1.0
    battery_endurance_s: float = 3600.0  # armed time from full to empty
    battery_full_v: float = 16.8
    battery_empty_v: float = 13.2

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Raises ValueError naming the first bad setting."""
        if self.estimate not in ESTIMATE_GRADES:
            raise ValueError(f"vehicle.estimate: {self.estimate!r} is not one of {', '.join(ESTIMATE_GRADES)}")
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or f.name in ("px4", "estimate"):
                continue
            vals = v if isinstance(v, tuple) else (v,)
            for x in vals:
                if not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                    raise ValueError(f"vehicle.{f.name}: {v!r} is not a finite number")
            if f.name.endswith(("_s", "_m_s", "_per_s", "_hz", "_sigma_m", "_sigma_rad", "_m_s2", "_m", "_v")) and not (
                f.name.startswith(("initial_", "wind_", "gps_offset_"))
            ):
                if any(float(x) < 0 for x in vals):
                    raise ValueError(f"vehicle.{f.name}: {v!r} must not be negative")
        for name in ("pitch_tau_s", "roll_tau_s", "z_tau_up_s", "z_tau_down_s", "z_tau_end_climb_s", "yaw_rate_tau_s", "gps_walk_tau_s", "gps_rate_tau_s", "gps_velocity_tau_s", "gps_yaw_offset_tau_s",
                     "gust_tau_s", "battery_endurance_s", "accel_gain"):
            if getattr(self, name) <= 0:
                raise ValueError(f"vehicle.{name}: must be > 0")
        for name in ("takeoff_stall_prob", "battery_start_frac"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"vehicle.{name}: must be within 0..1")
        for name, (n, axes) in _VECTOR_FIELDS.items():
            if len(getattr(self, name)) != n:
                raise ValueError(f"vehicle.{name}: needs {n} values ({axes})")
        for k, v in self.px4.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(float(v)):
                raise ValueError(f"vehicle.{k}: {v!r} is not a finite number")

    @classmethod
    def from_cfg(cls, cfg: dict[str, Any] | None) -> "VehicleParams":
        """From a scenario's [vehicle] table: field names, PX4 parameter names (upper case, into ``px4``), and an
        optional [vehicle.px4] sub-table. Unknown keys raise ValueError naming the key."""
        cfg = dict(cfg or {})
        px4 = default_px4_params()
        sub = cfg.pop("px4", None) or {}
        if not isinstance(sub, dict):
            raise ValueError("vehicle.px4: must be a table of PX4 parameters")
        names = {f.name: f for f in fields(cls)}
        kw: dict[str, Any] = {}
        if cfg.get("estimate") == "px4-sitl":
            # the estimate fitted to real PX4 SITL (sim/vehicle/px4_sitl_grade.py); the table's own keys override it
            from sim.vehicle.px4_sitl_grade import PX4_SITL_VEHICLE

            cfg = {**PX4_SITL_VEHICLE, **cfg}
        for k, v in list(cfg.items()) + [(k, v) for k, v in sub.items()]:
            if k.isupper():
                px4[k] = v
            elif k == "wind_ned_m_s" and isinstance(v, (list, tuple)):
                vals = tuple(float(x) for x in v)
                kw[k] = vals[:2] if len(vals) == 3 else vals
            elif k in names and k != "px4":
                kw[k] = tuple(v) if isinstance(v, list) else v
            else:
                raise ValueError(f"vehicle.{k}: unknown vehicle setting")
        return cls(px4=px4, **kw)
