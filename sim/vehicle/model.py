"""VehicleModel: a PX4 multicopter in offboard as the follower sees it. Pure (time is an argument, no I/O).

What it reproduces (numbers in shared/reference/px4-sih-response.md, rules in px4-mavlink.md):

- arming rules (a setpoint stream above 2 Hz and an armable mode), PX4's modes with their HEARTBEAT values,
  COMMAND_ACK codes (PX4 may answer twice) and status texts;
- take-off by a z setpoint (spool-up, "Takeoff detected", lift-off, limited climb), landing (AUTO.LAND),
  landing detection and auto-disarm (COM_DISARM_LAND), auto preflight disarm (COM_DISARM_PRFLT);
- the offboard-loss failsafe after COM_OF_LOSS_T with the COM_OBL_RC_ACT action;
- horizontal velocity: PX4's velocity PID (MPC_XY_VEL_*) against the airframe's linear drag, with a dead
  time and a thrust-direction lag kept in the body frame (so a yaw step couples into the velocity);
  position setpoints through MPC_XY_P with velocity feed-forward; tilt and acceleration limits;
- z: vz_sp = MPC_Z_P (z_sp - z) clamped to MPC_Z_VEL_MAX_UP/DN, a delay and a first-order inner loop;
- yaw: rate_sp = yaw_p wrap(yaw_sp - yaw) limited to MC_YAWRATE_MAX, a first-order rate loop, a dead time;
- roll and pitch from the thrust direction (the UWB antenna tilts with the body), wind, battery drain;
- the published estimate, graded "mocap" (mm white noise) or "gps" (a slow random walk, which the vehicle
  also flies on, as PX4 controls on its estimate).

Where: the commander in commander.py, the motion in dynamics.py, the published estimate and its error in
estimate.py; here the set-up and the read-only state.

Frames: world NED (x north, y east, z down; the ground is at the initial z), body FRD, yaw 0 north +
clockwise. Units SI.
"""

from __future__ import annotations

import numpy as np

from schemas import TruthPose, VehicleEvent
from sim.vehicle import modes as M
from sim.vehicle.commander import CommandOutcome, Commander
from sim.vehicle.dynamics import Dynamics
from sim.vehicle.estimate import EstimateError, message_stamp
from sim.vehicle.params import VehicleParams

__all__ = ["CommandOutcome", "VehicleModel"]


class VehicleModel(Commander, Dynamics, EstimateError):
    """The simulated PX4 multicopter (see the module docstring). ``rng`` drives the estimate noise and gusts."""

    def __init__(self, params: VehicleParams | None = None, rng: np.random.Generator | None = None) -> None:
        self.vehicle_params = params if params is not None else VehicleParams()
        self.vehicle_params.check()
        self.params: dict[str, float | int] = self.vehicle_params.px4  # PX4 parameters, live
        self._rng = rng if rng is not None else np.random.default_rng(0)
        p = self.vehicle_params
        x0, y0, z0 = (float(v) for v in p.initial_position_ned_m)
        self._init_dynamics(x0, y0, z0, float(p.initial_yaw_rad))
        self._init_commander(x0, y0, z0)
        self._init_estimate()

    # ------------------------------------------------------------------ read-only state
    @property
    def mode(self) -> str:
        """The PX4 mode as the HEARTBEAT shows it (e.g. OFFBOARD, POSCTL, AUTO.LAND, AUTO.LOITER)."""
        return self._nav

    @property
    def custom_mode(self) -> int:
        return M.custom_mode_of(self._nav)

    @property
    def base_mode(self) -> int:
        return M.base_mode_of(self._nav, self.armed, offboard_bare=not self._ever_sp)

    @property
    def system_status(self) -> int:
        """HEARTBEAT system_status (MAV_STATE): 0 not ready, 3 standby, 4 active, 5 critical (failsafe)."""
        if self.armed:
            return M.MAV_STATE_CRITICAL if self._failsafe else M.MAV_STATE_ACTIVE
        return M.MAV_STATE_STANDBY if self._can_arm(self._t) else M.MAV_STATE_UNINIT

    @property
    def landed_state(self) -> str:
        """on_ground, in_air, landing (AUTO.LAND in the air), as EXTENDED_SYS_STATE reports it."""
        if not self._in_air:
            return "on_ground"
        return "landing" if self._nav == M.AUTO_LAND else "in_air"

    @property
    def landed_state_code(self) -> int:
        return M.LANDED_STATE_CODE[self.landed_state]

    @property
    def failsafe(self) -> bool:
        return self._failsafe is not None

    @property
    def position_ned(self) -> np.ndarray:
        return np.array((self._x, self._y, self._z))

    @property
    def position_xyz(self) -> tuple[float, float, float]:
        """``position_ned`` as plain floats (x, y, z) m, NED."""
        return self._x, self._y, self._z

    @property
    def velocity_ned(self) -> np.ndarray:
        return np.array((self._vx, self._vy, self._vz))

    @property
    def yaw_rad(self) -> float:
        return self._yaw

    @property
    def yaw_rate_rad_s(self) -> float:
        return self._yaw_rate

    @property
    def roll_pitch_rad(self) -> tuple[float, float]:
        """Roll and pitch (rad, FRD) that point the thrust along the horizontal force it makes: the vehicle's
        acceleration plus the airframe's drag relative to the air (airframe_drag_per_s), in the yaw frame."""
        att = self._att if self._att is not None else self._attitude()
        return att[0], att[1]

    @property
    def q(self) -> tuple[float, float, float, float]:
        """Attitude quaternion (w, x, y, z), body FRD -> NED."""
        att = self._att if self._att is not None else self._attitude()
        return att[2]

    @property
    def battery_remaining_frac(self) -> float:
        p = self.vehicle_params
        f = p.battery_start_frac - self._armed_time_s / p.battery_endurance_s
        f = f if f < 1.0 else 1.0  # = max(0.0, min(1.0, f)), NaN -> 1.0 included, without the builtin calls
        return f if f > 0.0 else 0.0

    @property
    def battery_voltage_v(self) -> float:
        p = self.vehicle_params
        return p.battery_empty_v + (p.battery_full_v - p.battery_empty_v) * self.battery_remaining_frac

    @property
    def time_s(self) -> float:
        """The time the model has been stepped to."""
        return self._t

    # ------------------------------------------------------------------ outputs
    @property
    def home_ned(self) -> tuple[float, float, float]:
        """PX4's home position (x, y, z) m, local NED: the start point, then the (estimated) point of each arming."""
        return self._home

    def drain_events(self) -> list[VehicleEvent]:
        """Status texts, mode changes and failsafes since the last call (stamped when they happened)."""
        ev, self._events = self._events, []
        return ev

    def truth(self, t: float) -> TruthPose:
        return TruthPose(
            stamp=message_stamp(t),
            x_m=self._x,
            y_m=self._y,
            z_m=self._z,
            q=self.q,
            yaw_rad=self._yaw,
            vx_m_s=self._vx,
            vy_m_s=self._vy,
            vz_m_s=self._vz,
            body="vehicle",
        )
