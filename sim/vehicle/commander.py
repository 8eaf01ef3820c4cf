"""PX4's commander as the follower meets it: arming rules, modes, commands and their acks, the setpoint stream
(its dead times and the offboard-loss failsafe), take-off and landing detection, auto-disarm. A mixin of
VehicleModel (sim/vehicle/model.py), sharing its state; rules in shared/reference/px4-mavlink.md.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from schemas import VehicleEvent, VehicleSetpoint
from services.px4_gateway.refusals import RefusalReporter
from sim.vehicle import modes as M
from sim.vehicle.dynamics import AIR, CONTACT, FALL, GROUND

ARM_DENIED = "Arming denied: Resolve system health failures first"
DISARM_DENIED = "Disarming denied: not landed"

ACK_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
ACK_TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
ACK_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
# the schemas CommandResult of each (written here, not taken from the gateway's table: the two sides stay independent)
_RESULT_OF_ACK = {ACK_ACCEPTED: "accepted", ACK_TEMPORARILY_REJECTED: "temporarily_rejected", ACK_UNSUPPORTED: "unsupported"}


@dataclass
class CommandOutcome:
    """What PX4 answered: ``result`` (schemas CommandResult: the final answer), the STATUSTEXT ``reason`` if any,
    and every COMMAND_ACK result code sent (MAV_RESULT; PX4 acks DO_SET_MODE twice)."""

    result: str
    reason: str = ""
    acks: list[int] = field(default_factory=list)


def _answer(acks: list[int], reason: str = "") -> CommandOutcome:
    """PX4's answer of COMMAND_ACKs ``acks`` (MAV_RESULT codes): the last one is the result."""
    return CommandOutcome(_RESULT_OF_ACK[acks[-1]], reason, acks)


class Commander:
    """The commander's part of VehicleModel: the inputs (``apply_setpoint``, ``command``) and ``_supervise``,
    which the dynamics call once per step."""

    def _init_commander(self, x0: float, y0: float, z0: float) -> None:
        self.armed = False
        self._user_mode = M.AUTO_LOITER  # the mode the user chose last
        self._armable_mode = M.AUTO_LOITER  # the last user mode that allows arming (shown after a disarm)
        self._nav = M.AUTO_LOITER  # the mode actually running (differs under a failsafe)
        self._failsafe: str | None = None  # the failsafe mode while one is active
        self._t_arm = 0.0
        self._took_off = False  # since arming
        self._takeoff_req_t: float | None = None
        self._in_air = False  # the land detector's view ("Takeoff detected" .. "Landing detected")
        self._takeoff_climb = False
        self._t_liftoff = 0.0
        self._t_contact = 0.0
        self._t_landed: float | None = None
        self._hold = (x0, y0, z0, self._yaw)
        # PX4's home position (local NED, m): set where the vehicle starts (PX4: at its first valid position) and
        # again at every arming on the ground, from the estimate (as PX4's commander does)
        self._home: tuple[float, float, float] = (x0, y0, z0)
        self._armed_time_s = 0.0
        # setpoints (active values after their dead time) and the queues before it
        self._sp_xy: tuple | None = None  # (x, y, vx, vy), None entries not controlled
        self._sp_z: tuple | None = None  # (z, vz)
        self._sp_yaw: tuple | None = None  # (yaw, yaw_rate)
        self._z_hold = z0
        self._q_xy: deque = deque()
        self._q_z: deque = deque()
        self._q_yaw: deque = deque()
        self._q_next = math.inf  # no queued setpoint is due before this time (s): a lower bound of the heads
        self._latest_sp: VehicleSetpoint | None = None
        self._sp_times: deque = deque()
        self._last_sp_t: float | None = None
        self._ever_sp = False
        self.rejected_setpoints = 0
        self._refusals = RefusalReporter(min_interval_s=1.0)  # events at most 1/s, a burst's last flushed
        self._events: list[VehicleEvent] = []
        self._shown_mode = self._nav

    def apply_setpoint(self, t: float, sp: VehicleSetpoint) -> None:
        """A setpoint arriving at ``t`` (s): proof of life for offboard; its fields take effect after the dead
        times (x/y position or velocity, z or vz, yaw or yaw rate; a None field is not controlled)."""
        vals = (sp.x_m, sp.y_m, sp.z_m, sp.vx_m_s, sp.vy_m_s, sp.vz_m_s, sp.yaw_rad, sp.yaw_rate_rad_s)
        bad = ""
        n_set = 0  # fields given
        for v in vals:
            if v is not None:
                if not math.isfinite(v):
                    bad = "a field is not finite"
                    break
                n_set += 1
        if not bad:
            if (sp.x_m is None) != (sp.y_m is None) or (sp.vx_m_s is None) != (sp.vy_m_s is None):
                bad = "x/y (or vx/vy) must come as a pair"
            elif n_set == 0:
                bad = "the setpoint controls nothing"
        if bad:
            self.rejected_setpoints += 1
            report = self._refusals.refused(t, f"setpoint refused: {bad}")
            if report is not None:
                self._event(t, "setpoint_refused", report.text, 4)
            return
        p = self.vehicle_params
        self._latest_sp = sp
        self._last_sp_t = t
        self._ever_sp = True
        times = self._sp_times
        times.append(t)
        while times and times[0] <= t - p.stream_window_s:
            times.popleft()
        self._q_xy.append((t + p.xy_delay_s, (sp.x_m, sp.y_m, sp.vx_m_s, sp.vy_m_s)))
        self._q_z.append((t + p.z_setpoint_delay_s, (sp.z_m, sp.vz_m_s)))
        self._q_yaw.append((t + p.yaw_delay_s, (sp.yaw_rad, sp.yaw_rate_rad_s)))
        due = min(t + p.xy_delay_s, t + p.z_setpoint_delay_s, t + p.yaw_delay_s)
        if due < self._q_next:
            self._q_next = due
        # a fallback failsafe (Position/Altitude/Stabilized) clears as soon as the stream is back
        if self._failsafe in (M.POSCTL, M.ALTCTL, M.STABILIZED) and self._user_mode == M.OFFBOARD:
            self._failsafe = None
            self._set_nav(t, M.OFFBOARD)

    def command(self, t: float, action: str, force: bool = False) -> CommandOutcome:
        """Executes a command at ``t``: "arm" "disarm" "offboard" "land" "hold". ``force`` skips the checks
        (PX4's 21196), for a disarm in the air."""
        if action == "arm":
            out = self._cmd_arm(t, force)
        elif action == "disarm":
            out = self._cmd_disarm(t, force)
        elif action == "offboard":
            out = self._cmd_offboard(t)
        elif action == "land":
            out = self._cmd_land(t)
        elif action == "hold":
            out = self._cmd_hold(t)
        else:
            out = _answer([ACK_UNSUPPORTED], f"unknown action {action!r}")
        self._att = None  # a command may disarm or reset the loops
        self._check_mode(t)
        return out

    def _stream_ok(self, t: float) -> bool:
        """Setpoints above stream_min_rate_hz during the last stream_window_s, the last one not stale."""
        p = self.vehicle_params
        if self._last_sp_t is None or t - self._last_sp_t > float(self.params["COM_OF_LOSS_T"]):
            return False
        times = self._sp_times
        lo = t - p.stream_window_s
        n = sum(1 for s in times if lo < s <= t + 1e-9)
        return n > p.stream_min_rate_hz * p.stream_window_s

    def _offboard_available(self, t: float) -> bool:
        return self._last_sp_t is not None and t - self._last_sp_t <= float(self.params["COM_OF_LOSS_T"])

    def _can_arm(self, t: float) -> bool:
        p = self.vehicle_params
        if t < p.preflight_checks_s or self._phase != GROUND:
            return False
        mode = self._nav
        if mode == M.OFFBOARD:
            return self._stream_ok(t)
        if mode == M.AUTO_LOITER:
            return p.has_global_position
        return mode in (M.POSCTL, M.ALTCTL, M.STABILIZED)

    def _cmd_arm(self, t: float, force: bool) -> CommandOutcome:
        if self.armed:
            return _answer([ACK_ACCEPTED])
        if not (force and self._phase == GROUND) and not self._can_arm(t):
            self._status(t, ARM_DENIED, 2)
            return _answer([ACK_TEMPORARILY_REJECTED], ARM_DENIED)
        self.armed = True
        self._t_arm = t
        hx, hy, hz, _ = self._est_xyz_yaw()
        self._home = (hx, hy, hz)  # PX4 sets home at arming (on the ground, from its estimate)
        self._took_off = False
        self._takeoff_req_t = None
        self._t_landed = None
        self._reset_loops()
        self._status(t, "Armed by external command", 6)
        return _answer([ACK_ACCEPTED])

    def _cmd_disarm(self, t: float, force: bool) -> CommandOutcome:
        if not self.armed:
            return _answer([ACK_ACCEPTED])
        if self._in_air and not force:
            self._status(t, DISARM_DENIED, 4)
            return _answer([ACK_TEMPORARILY_REJECTED], DISARM_DENIED)
        self._disarm(t, "Disarmed by external command")
        return _answer([ACK_ACCEPTED])

    def _cmd_offboard(self, t: float) -> CommandOutcome:
        if self.armed and not self._offboard_available(t):
            # SIH: ACK 0 (mode intention taken), then ACK 1 (the mode cannot run)
            return _answer([ACK_ACCEPTED, ACK_TEMPORARILY_REJECTED], "offboard setpoint stream not available")
        self._user_mode = M.OFFBOARD
        self._armable_mode = M.OFFBOARD
        self._failsafe = None
        self._set_nav(t, M.OFFBOARD)
        return _answer([ACK_ACCEPTED, ACK_ACCEPTED])

    def _cmd_land(self, t: float) -> CommandOutcome:
        self._user_mode = M.AUTO_LAND
        self._failsafe = None
        self._enter_land()
        if self.armed and self._phase == GROUND and not self._in_air:
            self._t_landed = t  # already on the ground: the landed auto-disarm applies
        self._set_nav(t, M.AUTO_LAND)
        return _answer([ACK_ACCEPTED])

    def _cmd_hold(self, t: float) -> CommandOutcome:
        if not self.vehicle_params.has_global_position:
            reason = "Switching to Hold is currently not possible"
            self._status(t, reason, 4)
            return _answer([ACK_TEMPORARILY_REJECTED], reason)
        self._user_mode = M.AUTO_LOITER
        self._armable_mode = M.AUTO_LOITER
        self._failsafe = None
        self._enter_hold()
        self._set_nav(t, M.AUTO_LOITER)
        return _answer([ACK_ACCEPTED])

    def _event(self, t: float, kind: str, text: str, severity: int | None = None) -> None:
        self._events.append(VehicleEvent(stamp=max(0.0, float(t)), kind=kind, text=text[:256], severity=severity))  # type: ignore[arg-type]

    def _status(self, t: float, text: str, severity: int) -> None:
        self._event(t, "status_text", text, severity)

    def _set_nav(self, t: float, mode: str) -> None:
        self._nav = mode
        self._check_mode(t)

    def _check_mode(self, t: float) -> None:
        if self._nav != self._shown_mode:
            self._shown_mode = self._nav
            self._event(t, "mode_change", self._nav, 6)

    def _enter_hold(self) -> None:
        x, y, z, yaw = self._est_xyz_yaw()
        self._hold = (x, y, z, yaw)

    def _enter_land(self) -> None:
        x, y, z, yaw = self._est_xyz_yaw()
        self._hold = (x, y, z, yaw)

    def _disarm(self, t: float, text: str) -> None:
        self.armed = False
        self._status(t, text, 6)
        self._failsafe = None
        self._takeoff_req_t = None
        self._takeoff_climb = False
        self._user_mode = self._armable_mode
        self._set_nav(t, self._armable_mode)
        if self._phase in (AIR, CONTACT):
            self._phase = FALL if self._z < self.ground_z_m - 1e-3 else GROUND
        if self._phase == GROUND:
            self._in_air = False
            self._vx = self._vy = self._vz = 0.0
            self._yaw_rate = 0.0
        self._reset_loops()

    def _start_failsafe(self, t: float) -> None:
        act = int(self.params.get("COM_OBL_RC_ACT", 4))
        target = M.OFFBOARD_LOSS_ACTION.get(act, M.POSCTL)
        self._status(t, "Failsafe activated", 2)
        self._event(t, "failsafe", f"offboard signal lost (COM_OBL_RC_ACT {act}): {target}", 2)
        if target in ("TERMINATION", "DISARM"):
            self._failsafe = None
            self._disarm(t, "Disarmed by failsafe" if target == "DISARM" else "Flight termination active")
            return
        if target == M.AUTO_LOITER and not self.vehicle_params.has_global_position:
            target = M.AUTO_LAND
        self._failsafe = target
        if target == M.AUTO_LAND:
            self._enter_land()
        elif target in (M.AUTO_LOITER, M.AUTO_RTL):
            self._enter_hold()
        self._set_nav(t, target)

    def _climb_requested(self) -> bool:
        if self._nav != M.OFFBOARD:
            return False
        sp = self._latest_sp
        if sp is None:
            return False
        if sp.z_m is not None:
            return sp.z_m < self.ground_z_m - self.vehicle_params.takeoff_min_height_m
        return sp.vz_m_s is not None and sp.vz_m_s < -0.2

    def _pop_due(self, tn: float) -> None:
        q = self._q_xy
        while q and q[0][0] <= tn:
            self._sp_xy = q.popleft()[1]
        q = self._q_z
        while q and q[0][0] <= tn:
            v = q.popleft()[1]
            if v[0] is None and v[1] is None and (self._sp_z is None or self._sp_z[0] is not None or self._sp_z[1] is not None):
                self._z_hold = self._z + self._bias[2]
            self._sp_z = v
        q = self._q_yaw
        while q and q[0][0] <= tn:
            self._sp_yaw = q.popleft()[1]
        nxt = math.inf
        for q in (self._q_xy, self._q_z, self._q_yaw):
            if q and q[0][0] < nxt:
                nxt = q[0][0]
        self._q_next = nxt

    def _supervise(self, tn: float) -> None:
        """The commander: failsafe, take-off and landing detection, auto-disarm."""
        px = self.params
        if tn >= self._q_next:  # a queued setpoint is due (skips the queue checks on most steps)
            self._pop_due(tn)
        if self._refusals.held:  # the rest of a burst of refused setpoints, once it is over
            report = self._refusals.flush(tn)
            if report is not None:
                self._event(tn, "setpoint_refused", report.text, 4)
        if not self.armed:
            return
        # offboard loss
        if self._nav == M.OFFBOARD and self._failsafe is None:
            last = self._last_sp_t
            if last is None or tn - last > float(px["COM_OF_LOSS_T"]) + self.vehicle_params.failsafe_latency_s:
                self._start_failsafe(tn)
                if not self.armed:
                    return
        p = self.vehicle_params
        if self._phase == GROUND:
            spool = float(px.get("COM_SPOOLUP_TIME", 1.0))
            if tn - self._t_arm >= spool and self._climb_requested():
                if self._takeoff_req_t is None:
                    self._takeoff_req_t = tn
                    self._t_landed = None  # taking off again: no landed auto-disarm
                tr = self._takeoff_req_t
                if not self._in_air and tn >= tr + (p.takeoff_detect_after_arm_s - spool):
                    self._in_air = True
                    self._took_off = True
                    self._status(tn, "Takeoff detected", 6)
                if tn >= tr + (p.liftoff_after_arm_s - spool):
                    self._phase = AIR
                    self._in_air = True
                    self._takeoff_climb = True
                    self._t_liftoff = tn
                    if p.takeoff_stall_prob > 0.0:
                        self._stall_pending = bool(self._rng.random() < p.takeoff_stall_prob)
                    self._reset_loops()
            elif not self._in_air:
                self._takeoff_req_t = None
            if self._in_air and self._phase == GROUND and not self._climb_requested():
                # asked to go back down before lift-off: the land detector says landed again
                self._in_air = False
                self._takeoff_req_t = None
            prflt = float(px.get("COM_DISARM_PRFLT", 10.0))
            if not self._took_off and not self._in_air and prflt > 0 and tn - self._t_arm >= prflt:
                self._disarm(tn, "Disarmed by auto preflight disarming")
                return
            if self._t_landed is not None and not self._in_air:
                dl = float(px.get("COM_DISARM_LAND", 2.0))
                if dl > 0 and tn - self._t_landed >= dl:
                    self._disarm(tn, "Disarmed by landing")
                    return
        elif self._phase == CONTACT:
            if tn - self._t_contact >= p.land_detect_s:
                self._phase = GROUND
                self._in_air = False
                self._t_landed = tn
                self._takeoff_req_t = None
                self._status(tn, "Landing detected", 6)
        # the RTL stand-in: fly home at the current height, then land
        if self._nav == M.AUTO_RTL and self._phase == AIR:
            x0, y0, _ = self.vehicle_params.initial_position_ned_m
            if math.hypot(self._x - x0, self._y - y0) < 0.3:
                self._failsafe = M.AUTO_LAND if self._failsafe else None
                self._enter_land()
                self._set_nav(tn, M.AUTO_LAND)
