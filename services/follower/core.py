"""FollowerCore: the follower's mission state machine around a control law. Pure: inputs and ``now`` in, outputs out.

Modes: idle -> (start) arming (stream >= 1 s, offboard, arm) -> takeoff -> follow <-> hover -> landing -> done;
hold (operator) and pilot (the pilot switched out of OFFBOARD) from the flying modes. Where each event leads is
the table in mission.py; this module decides when an event happens. The law's commands pass the separation guard
(separation.py), the drone-to-drone guard (peers.py, with other vehicles' states) and the safety limits
(safety.py). World frame local NED, heights above the origin (= -z). Time ``now`` in s on the deployment's time
base. No I/O, no clock.

Position hold: take-off, hover (every loss state) and hold send the horizontal position where the state began
(x, y with a zero velocity feed-forward; in the air carried 0.72 s along the velocity, where PX4's own stop
ends, so the vehicle is not flown back over its braking distance), not a bare zero velocity, so an estimator's
drift cannot slide the vehicle away.

Restarts: a start on a vehicle already in the air sends no arm and no take-off. It is refused when the vehicle
flies in a pilot's mode (POSCTL, ALTCTL, MANUAL, STABILIZED, ACRO, RATTITUDE: the pilot has taken over, and a
stream alone could pull PX4 back into OFFBOARD) or is disarmed; otherwise the follower streams, asks for
offboard (unless PX4 is in it already) and follows from the current height. ``auto_start`` never takes over a
vehicle that is armed or in the air. The geofence centre is the vehicle's home (VehicleState.home_x_m/home_y_m,
which survives a follower restart), else the first armed position, else (a restart in the air without a home)
the local origin, which PX4 sets at the take-off point.

Vehicle-state gaps: while the follower streams and the vehicle state is stale (older than vehicle_stale_s, link
lost, no position), it sends one stop setpoint (zero velocity; only while the latest state is at most 0.75 s
old, before PX4's 1 s offboard loss can have happened), then no setpoint and no automatic command until a
fresh state. PX4 returns
to OFFBOARD by itself when a stream resumes after its failsafe, so the stream resumes only on a state stamped
at or after the moment the follower noticed the gap's end (a state from before it may predate the failsafe),
and only if that state still shows OFFBOARD and armed; any other mode is the pilot's or PX4's decision
(mode pilot, or done when disarmed on the ground), and the follower never asks for offboard again on its own.

Clock-base jumps: vehicle stamps are read through a StampSync (inputs.py). A state more than max_future_s in
the future is refused; when the refused states of 1 s of their own stamps keep one offset to ``now`` (within
0.2 s), that offset is adopted as the source's new time base (a reconnection, a clock step) and counted in
``clock_resyncs``; our own lagging sim clock never qualifies (its ``now`` stands still, the offsets grow).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import msgspec

from schemas.follower import FollowerControl, FollowerMode, FollowerStatus
from schemas.uwb import UwbMeasurement
from schemas.vehicle import VehicleCommand, VehicleEvent, VehicleSetpoint, VehicleState
from services.follower.config import FollowerConfig
from services.follower.controllers import ControlCommand, make_controller
from services.follower.controllers.base import NO_DIAGNOSTICS, ControllerDiagnostics
from services.follower.inputs import StampSync, mounted, uwb_problem, vehicle_problem
from services.follower.mission import COMMANDING, FLYING, HOLDING, STARTED, STARTING_UP, InvalidTransition, MissionEvent, next_mode
from services.follower.peers import PeerParams, guard_peers, nearest_peer
from services.follower.separation import RESTART_S as GUARD_RESTART_S
from services.follower.separation import TargetSeparation
from services.follower.safety import (
    clamp_speed,
    clamp_to_circle,
    geofence_violation,
    limit_yaw_step,
    push_out_of_bubble,
    remove_approach,
)

_STOP_S = 0.72  # a hold point lies this far ahead along the velocity: PX4's stop from a velocity (t63 of 1 -> 0 m/s)
_BRAKE_MAX_AGE_S = 0.75  # a gap's stop setpoint only while the latest state is this young (PX4's offboard loss: 1 s)
# PX4 modes in which a pilot flies the vehicle by the sticks: a start in the air is refused in them
PILOT_MODES = ("POSCTL", "ALTCTL", "MANUAL", "STABILIZED", "ACRO", "RATTITUDE")
_YAW_DT_CAP_S = 0.2  # the yaw-rate limit never allows more than this much time's worth of turn per emission
_MAX_PEERS = 64  # other vehicles' states kept for the drone-to-drone guard (the stalest goes beyond this)


NoteKind = Literal["transition", "rejected", "guard"]


@dataclass
class FollowerOutput:
    """What one input or tick produced: a setpoint to publish, commands to send, the status (ticks only).

    ``notes``: (kind, text) for the service's log: a mode or reason change, a rejected input (logged at a
    limited rate), a guard starting or stopping to act.
    """

    setpoint: VehicleSetpoint | None = None
    commands: list[VehicleCommand] = field(default_factory=list)
    status: FollowerStatus | None = None
    notes: list[tuple[NoteKind, str]] = field(default_factory=list)


@dataclass
class _Pending:
    """A command sent to the flight controller, waiting for its final result."""

    id: int
    action: str
    sent_at: float


StartPhase = Literal["", "stream", "offboard", "arm"]  # arming: streaming first, then asking for offboard, then arm
_BEFORE_ARM: frozenset[StartPhase] = frozenset({"stream", "offboard"})
HoverCause = Literal["", "uwb", "vehicle", "geofence"]  # why the follower hovers ("": not hovering yet)
_LOSS_CAUSES: frozenset[HoverCause] = frozenset({"uwb", "vehicle"})  # hovers that end when the data is fresh again


@dataclass
class _StartUp:
    """The start-up: asked for, in which phase, from the ground or in the air."""

    pending: bool = False  # a start waits until the vehicle and the UWB are ready
    auto: bool = False  # the pending start is the auto-start (never takes over a flying vehicle)
    auto_refusal: str = ""  # why the auto-start did not take the vehicle (kept in the idle reason)
    in_flight: bool = False  # the current start-up began with the vehicle in the air: no arm, no take-off
    phase: StartPhase = ""
    stream_start: float = 0.0  # when the stream began, s
    takeoff_start: float = 0.0  # when the arm was accepted, s
    took_off: bool = False  # the take-off is done (the geofence floor applies)


@dataclass
class _Commands:
    """The exchange of commands with the flight controller: ids, the one waiting, retries."""

    next_id: int = 1
    pending: _Pending | None = None
    retry_at: float | None = None
    retry_action: str | None = None
    attempts: dict[str, int] = field(default_factory=dict)  # failed attempts per action


@dataclass
class _Seen:
    """What the follower has seen of the vehicle since its start-up began."""

    offboard: bool = False  # the vehicle reported OFFBOARD (leaving it later is a takeover)
    armed: bool = False  # the vehicle reported armed (disarming later is a takeover or the end)
    battery_low: bool = False  # the low-battery landing was asked for (once)


@dataclass
class _Stream:
    """The offboard setpoint stream: on or off, its target and what went out last."""

    on: bool = False
    target: dict[str, float | None] = field(default_factory=dict)  # vx, vy, x, y, z, yaw of the next setpoint
    yaw_emitted: float | None = None  # the rate-limited yaw of the last setpoint, rad
    last_emit_t: float | None = None
    last_sp: VehicleSetpoint | None = None


@dataclass
class _Gap:
    """A vehicle-state gap while streaming (see the module docstring): no setpoints, no automatic commands."""

    active: bool = False
    since: float | None = None  # the latest state's stamp when the gap began
    end_after: float | None = None  # the gap ends on a fresh state stamped at or after this
    count: int = 0  # gaps so far


def _airborne(v: VehicleState) -> bool:
    """The flight controller says the vehicle is off the ground (landed states in_air, takeoff, landing)."""
    return v.landed_state in ("in_air", "takeoff", "landing")


def _in_flight(v: VehicleState) -> bool:
    """In the air as far as the follower can tell: an airborne landed state, or armed with it unknown."""
    return _airborne(v) or (v.armed and v.landed_state == "undefined")


def _float_or_none(v: Any) -> float | None:
    """``v`` as a float when it is a finite number within +-1e9, else None."""
    if v is None:
        return None
    if type(v) is float:  # the usual case (NaN fails the comparison, as an infinity does)
        return v if -1e9 <= v <= 1e9 else None
    return float(v) if _float_ok(v) else None


def _float_ok(v: Any) -> bool:
    """``v`` is a finite int or float (not a bool) within +-1e9."""
    if type(v) is float:  # the usual case, without the isinstance checks (NaN fails the comparison)
        return -1e9 <= v <= 1e9
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and abs(v) <= 1e9


class FollowerCore:
    """The follower's mission and safety around a control law (``controller``: "paper" or "uwbf").

    ``auto_start``: behave as if an operator sent ``start`` at construction (simulation only).
    ``command_id_base``: the first VehicleCommand.id (a service passes a per-run base so ids stay unique).
    """

    def __init__(self, config: FollowerConfig, controller: str = "paper", auto_start: bool = False, command_id_base: int = 1) -> None:
        self.config = config
        self.controller = make_controller(controller, config)
        self.controller_name = controller
        self.auto_start = auto_start
        self.mode: FollowerMode = "idle"
        self.reason = "waiting for vehicle state and UWB"
        self.rejected_inputs = 0
        self.invalid_transitions = 0  # events the mission table has no row for (a bug of the core; the mode kept)
        self.repeated_uwb = 0
        self.error_blocks = 0
        self.vehicle: VehicleState | None = None
        self._uwb_block: int | None = None
        self._uwb_stamp: float | None = None
        self._meas_stamp: float | None = None  # stamp of the latest valid measurement
        self._startup = _StartUp(pending=auto_start, auto=auto_start)
        self._cmds = _Commands(next_id=command_id_base)
        self._seen = _Seen()
        self._stream = _Stream()
        self._gap = _Gap()
        self._hover_cause: HoverCause = ""
        self._land_at: float | None = None  # land at this time (after a geofence hover)
        self._home_xy: tuple[float, float] | None = None
        self._diag_fields: dict[str, Any] = self._status_fields(NO_DIAGNOSTICS)  # the law's latest, as status fields
        self._fc_said: tuple[float, str] | None = None  # (now, text) of the latest failsafe / warning
        # the separation guard under every law, with the measured ranges and the target tracker it reads
        self.separation = TargetSeparation(config, self.controller)
        self._out = FollowerOutput()
        # the drone-to-drone guard (services/follower/peers.py): the other vehicles' latest states by name
        self._peers: dict[str, VehicleState] = {}
        self._peer_params = PeerParams(min_distance_m=config.peer_min_distance_m)
        self._peer_reason: tuple[float, str] | None = None  # (now, reason) of its latest step
        self.rejected_peer_states = 0
        self._vsync = StampSync(ahead_s=config.max_future_s, behind_s=config.vehicle_stale_s)
        self.control_id: int | None = None
        self.control_result = ""

    @property
    def gaps(self) -> int:
        """Vehicle-state gaps while streaming so far."""
        return self._gap.count

    @property
    def clock_resyncs(self) -> int:
        """Clock-base jumps of the vehicle state adopted (see the module docstring)."""
        return self._vsync.resyncs

    # --- inputs ---------------------------------------------------------------------------------------------
    def on_uwb(self, msg: UwbMeasurement, now: float) -> FollowerOutput:
        """A UWB sample. A control step runs on each NEW valid one (new block, newer stamp) while following."""
        self._out = FollowerOutput()
        problem = uwb_problem(msg, self.config, now)
        if problem is not None:
            return self._reject("uwb", problem)
        if self._uwb_block is not None and msg.block == self._uwb_block:
            self.repeated_uwb += 1  # a repeated block is stale, whatever its stamp says
            return self._out
        if self._uwb_stamp is not None and msg.stamp <= self._uwb_stamp:
            self.repeated_uwb += 1
            return self._out
        self._uwb_block, self._uwb_stamp = msg.block, msg.stamp
        m = mounted(msg, self.config)
        if m is None:
            self.error_blocks += 1
            return self._out
        self._meas_stamp = m.stamp
        self.separation.record(m, self.vehicle)
        if now - m.stamp > self.config.hover_after_s:
            return self._out  # already stale on arrival
        self._check_resume(now)
        self._maybe_start(now)
        if self.mode == "follow" and self._vehicle_fresh(now):
            cmd = self.controller.on_measurement(m, self.vehicle, now)
            if cmd is not None:
                self._apply(cmd, now)
        elif self.mode == "takeoff" and self._vehicle_fresh(now):
            self.controller.observe(m, self.vehicle, now)  # estimators settle while climbing; no command
        return self._out

    def on_vehicle_state(self, msg: VehicleState, now: float) -> FollowerOutput:
        """The flight controller's state: take-off progress, pilot takeover, battery, geofence, landing."""
        self._out = FollowerOutput()
        problem = vehicle_problem(msg, now, math.inf)
        if problem is not None:
            return self._reject("vehicle", problem)
        resyncs = self._vsync.resyncs
        stamp, problem = self._vsync.judge(msg.stamp, now)
        if stamp is None:
            return self._reject("vehicle", problem or "stamp out of time")
        if self._vsync.resyncs != resyncs:
            self._out.notes.append(("transition", f"vehicle state clock base jumped: reading its stamps {self._vsync.offset_s:+.3f} s "
                                                  f"off (resync {self._vsync.resyncs})"))
        if stamp != msg.stamp:
            msg = msgspec.structs.replace(msg, stamp=stamp)  # on the follower's time base from here on
        prev = self.vehicle
        if prev is not None and msg.stamp < prev.stamp and prev.stamp - msg.stamp <= 1.0:
            return self._out  # out of order (a step further back: the source's clock went back; taken, as stale)
        c = self.config
        if prev is not None and self._stream.on and not self._gap.active and msg.stamp - prev.stamp > c.vehicle_stale_s:
            self._enter_gap(f"vehicle state gap of {msg.stamp - prev.stamp:.2f} s", now, brake=False)  # no tick saw it
        self.vehicle = msg
        if self._gap.active:
            if self._vehicle_fresh(now) and self._gap.end_after is None:
                self._gap.end_after = now  # a state from before this moment may predate PX4's failsafe
            gap_over = self._gap.end_after is not None and msg.stamp >= self._gap.end_after and self._vehicle_fresh(now)
        if self.mode in COMMANDING and self._stream.on:
            if msg.flight_mode == "OFFBOARD":
                self._seen.offboard = True
            elif self._seen.offboard or (self._startup.in_flight and msg.flight_mode in PILOT_MODES):
                gap = f" during a {now - self._gap.since:.2f} s vehicle-state gap" if self._gap.active and self._gap.since is not None else ""
                self._to_pilot(f"flight mode changed to {msg.flight_mode}{gap} without the follower asking", now)
                return self._out
            if msg.armed:
                self._seen.armed = True
            elif self._seen.armed:
                if _airborne(msg):
                    self._to_pilot("vehicle disarmed in the air without the follower asking", now)
                else:
                    self._stop_streaming()
                    self._transition("disarmed", "vehicle disarmed on the ground without the follower asking")
                return self._out
        if self.mode == "pilot" and not msg.armed and msg.landed_state == "on_ground":
            self._transition("landed", "landed and disarmed (the pilot's or PX4's landing)")
            return self._out
        if self.mode == "landing" and not msg.armed and not _airborne(msg):
            self._stop_streaming()
            self._cmds.pending = None
            self._cmds.retry_at = None
            self._transition("landed", "landed and disarmed")
            return self._out
        if self._gap.active:
            if not gap_over:
                return self._out
            self._end_gap(now)
        if (
            self.mode in COMMANDING and self._stream.on and msg.armed and not self._seen.battery_low
            and msg.battery_remaining_frac is not None and msg.battery_remaining_frac < c.low_battery_frac
        ):
            self._seen.battery_low = True
            self._land(now, f"low battery: {msg.battery_remaining_frac:.0%} < {c.low_battery_frac:.0%}")
            return self._out
        if self.mode in STARTING_UP and self._stream.on and not self._startup.in_flight and msg.landed_state == "on_ground":
            # on the ground the vehicle cannot move: its estimate's wander is no motion. The take-off holds the
            # estimate where the vehicle leaves the ground, so that wander is not flown once airborne.
            if self._stream.target.get("x") is not None:
                self._stream.target["x"], self._stream.target["y"] = msg.x_m, msg.y_m
        if self.mode == "takeoff" and msg.armed and abs(-msg.z_m - c.flight_height_m) <= c.takeoff_tolerance_m:
            self.controller.reset()
            self._startup.took_off = True
            self._transition("height_reached", f"take-off height {-msg.z_m:.2f} m reached")
        centre = self._fence_centre()
        if self.mode in FLYING and self._stream.on and centre is not None:
            if not (self.mode == "hover" and self._hover_cause == "geofence"):
                floor = c.geofence_floor_m if self._startup.took_off else None  # no floor before the take-off is done
                why = geofence_violation(msg.x_m, msg.y_m, msg.z_m, centre, c.geofence_radius_m, floor, c.geofence_ceiling_m)
                if why is not None:
                    self._hover("geofence", "geofence", why + f"; landing in {c.geofence_hover_s:g} s", now)
                    self._land_at = now + c.geofence_hover_s
                    return self._out
        self._check_resume(now)
        self._maybe_start(now)
        return self._out

    def on_peer_state(self, vehicle: str, msg: VehicleState, now: float) -> FollowerOutput:
        """Another vehicle's state (same local NED frame): kept for the drone-to-drone guard, which acts on the
        law's velocity commands while following. Never this vehicle's own state."""
        self._out = FollowerOutput()
        problem = vehicle_problem(msg, now, self.config.max_future_s)
        if problem is not None:
            self.rejected_peer_states += 1
            self._out.notes.append(("rejected", f"rejected peer state of {vehicle}: {problem}"))
            return self._out
        prev = self._peers.get(vehicle)
        if prev is not None and msg.stamp <= prev.stamp:
            return self._out  # out of order or repeated
        if prev is None and len(self._peers) >= _MAX_PEERS:
            del self._peers[min(self._peers, key=lambda k: self._peers[k].stamp)]
        self._peers[vehicle] = msg
        return self._out

    def on_vehicle_event(self, msg: VehicleEvent, now: float) -> FollowerOutput:
        """The final result of one of the follower's commands (other events are ignored here)."""
        self._out = FollowerOutput()
        if msg.kind in ("failsafe", "mode_change") or (msg.kind == "status_text" and msg.severity is not None and msg.severity <= 4):
            if msg.text:
                self._fc_said = (now, msg.text)  # quoted in the reason of a takeover that follows
        p = self._cmds.pending
        if msg.kind != "command_result" or p is None or msg.command_id != p.id:
            return self._out
        if msg.result == "in_progress":
            p.sent_at = now  # still working: wait another timeout
            return self._out
        self._cmds.pending = None
        if msg.result == "accepted":
            self._on_accepted(p.action, now)
        else:
            self._on_failed(p.action, f"{msg.result}" + (f": {msg.text}" if msg.text else ""), now)
        return self._out

    def on_control(self, msg: FollowerControl, now: float) -> FollowerOutput:
        """An operator's request: start, hold or land (each works in every mode).

        Its ``id`` (if any) and what became of it ("accepted: ...", "ignored: ...", "refused: ...", one line) are
        echoed in every following status (control_id, control_result): the operator's acknowledgement.
        """
        self._out = FollowerOutput()
        if msg.action == "start":
            result = self._start(now, msg.source)
        elif msg.action == "hold":
            result = self._hold(now, msg.source)
        elif msg.action == "land":
            result = self._land(now, f"land requested by {msg.source}")
        else:  # the schema allows no other action; a newer operator tool might send one
            result = f"refused: unknown action {msg.action!r}"
        result = " ".join(result.split())[:128]
        if msg.id is not None:
            self.control_id, self.control_result = msg.id, result
        self._out.notes.append(("transition", f"control {msg.action} from {msg.source}" + (f" (id {msg.id})" if msg.id is not None else "") + f": {result}"))
        return self._out

    def tick(self, now: float) -> FollowerOutput:
        """The 10 Hz tick: timeouts and retries, freshness, the setpoint stream and the status."""
        self._out = FollowerOutput()
        c = self.config
        if self._stream.on and not self._gap.active and not self._vehicle_fresh(now):
            v = self.vehicle
            if self.mode == "arming" and self._startup.phase in _BEFORE_ARM and not (v is not None and (v.armed or _in_flight(v))):
                self._abort_start_if_unready(now)  # on the ground before the arm: back to idle, start pending
            else:
                self._enter_gap(f"vehicle state stale ({self._vehicle_why(now)})", now)
        if self._gap.active:  # no automatic command until a fresh state (a result may still come in)
            self._out.status = self._status(now)
            return self._out
        p = self._cmds.pending
        if p is not None and now - p.sent_at > c.command_timeout_s:
            self._cmds.pending = None
            self._on_failed(p.action, f"timeout: no result within {c.command_timeout_s:g} s", now)
        if self._cmds.retry_at is not None and now >= self._cmds.retry_at and self._cmds.retry_action is not None:
            action, self._cmds.retry_at, self._cmds.retry_action = self._cmds.retry_action, None, None
            self._send(action, now)
        if self.mode == "arming" and self._startup.phase == "stream" and now - self._startup.stream_start >= c.stream_before_offboard_s:
            if not self._abort_start_if_unready(now):
                v = self.vehicle
                if self._startup.in_flight and v is not None and v.flight_mode == "OFFBOARD":
                    self._startup.phase = ""
                    self._airborne_started(now, "already in OFFBOARD")  # PX4 still in offboard: nothing to ask
                else:
                    self._startup.phase = "offboard"
                    self._send("offboard", now)
        if self.mode == "takeoff" and now - self._startup.takeoff_start > c.takeoff_timeout_s:
            self._land(now, f"take-off height not reached within {c.takeoff_timeout_s:g} s")
        if self._land_at is not None and now >= self._land_at:
            self._land_at = None
            self._land(now, "left the geofence")
        age = self.measurement_age_s(now)
        if self.mode == "follow":
            if not self._vehicle_fresh(now):
                self._hover("stale", "vehicle", f"vehicle state stale ({self._vehicle_why(now)})", now)
            elif age is None or age > c.hover_after_s:
                self._hover("stale", "uwb", "UWB stale: " + ("no measurement" if age is None else f"latest valid sample {age:.2f} s old"), now)
            else:
                cmd = self.controller.on_tick(self.vehicle, now)
                if cmd is not None:
                    self._apply(cmd, now)
        elif self.mode == "hover" and self._hover_cause in _LOSS_CAUSES and (age is None or age > c.land_after_s):
            self._land(now, "UWB stale: " + ("no measurement" if age is None else f"latest valid sample {age:.2f} s old"))
        self._check_resume(now)
        self._maybe_start(now)
        if self.mode == "idle" and not self._startup.pending:
            why = self._ready_why(now)
            self._say(f"not ready: {why}" if why else (self._startup.auto_refusal or "ready; waiting for an operator start"))
        if self._stream.on and self._out.setpoint is None:
            self._emit(now)
        self._out.status = self._status(now)
        return self._out

    def _guarded(self, vx: float, vy: float, bearing: float | None, now: float) -> tuple[float, float]:
        """A law's horizontal velocity through the separation guard (separation.py, guard.py)."""
        g = self.separation.command(vx, vy, bearing, self.vehicle, now)
        if g.reset_law:
            self.controller.reset()
        if g.note is not None:
            self._out.notes.append(("guard", g.note))
        return g.vx_m_s, g.vy_m_s

    def _peer_guarded(self, vx: float, vy: float, now: float) -> tuple[float, float]:
        """A velocity command through the drone-to-drone guard (services/follower/peers.py)."""
        out = guard_peers(self.vehicle, self._peers, vx, vy, now, self.config.max_speed_m_s, self._peer_params)
        prev = self._peer_reason[1] if self._peer_reason is not None else "clear"
        if (out.reason == "clear") != (prev == "clear") or out.reason.split(" ", 2)[:2] != prev.split(" ", 2)[:2]:
            self._out.notes.append(("guard", f"drone-to-drone guard: {out.reason}"))
        self._peer_reason = (now, out.reason)
        return out.vx_m_s, out.vy_m_s

    # --- queries --------------------------------------------------------------------------------------------
    def measurement_age_s(self, now: float) -> float | None:
        """now - stamp of the latest valid UWB measurement, s; None before the first one."""
        return None if self._meas_stamp is None else now - self._meas_stamp

    def health(self) -> dict[str, Any]:
        """The core's counters and state for the service's health report (JSON-ready)."""
        centre = self._fence_centre()
        return {
            "mode": self.mode,
            "reason": self.reason,
            "rejected_inputs": self.rejected_inputs,
            "invalid_transitions": self.invalid_transitions,
            "rejected_peer_states": self.rejected_peer_states,
            "repeated_uwb": self.repeated_uwb,
            "error_blocks": self.error_blocks,
            "control_id": self.control_id,
            "control_result": self.control_result,
            "vehicle_state_gaps": self._gap.count,
            "clock_resyncs": self.clock_resyncs,
            "fence_centre_m": None if centre is None else [round(centre[0], 3), round(centre[1], 3)],
        }

    @property
    def streaming(self) -> bool:
        """True while the follower streams offboard setpoints."""
        return self._stream.on

    def _vehicle_why(self, now: float) -> str:
        v = self.vehicle
        if v is None:
            return "no vehicle state"
        if not v.link_ok:
            return "gateway reports the link to the flight controller lost"
        if not v.position_valid:
            return "no valid position estimate"
        age = now - v.stamp
        if age > self.config.vehicle_stale_s:
            return f"vehicle state {age:.2f} s old"
        return ""

    def _vehicle_fresh(self, now: float) -> bool:
        return self._vehicle_why(now) == ""

    def _uwb_fresh(self, now: float) -> bool:
        age = self.measurement_age_s(now)
        return age is not None and age <= self.config.hover_after_s

    # --- transitions ----------------------------------------------------------------------------------------
    def _transition(self, event: MissionEvent, reason: str) -> None:
        """The mission event ``event`` happened: the mode it leads to (services/follower/mission.py), and why.

        An event the table has no row for is a bug of the core; in flight it must not kill the follower (the
        vehicle would lose its setpoint stream): the mode is kept, counted (health ``invalid_transitions``) and
        said. The tests assert the count stays 0."""
        try:
            mode = next_mode(self.mode, event)
        except InvalidTransition as exc:
            self.invalid_transitions += 1
            self._out.notes.append(("transition", f"{exc}: mode {self.mode} kept ({reason})"))
            return
        self._goto(mode, reason)

    def _say(self, reason: str) -> None:
        """A new reason in the same mode (no transition)."""
        self._goto(self.mode, reason)

    def _goto(self, mode: FollowerMode, reason: str) -> None:
        if mode != self.mode or reason != self.reason:
            head = mode if mode == self.mode else f"{self.mode} -> {mode}"
            self._out.notes.append(("transition", f"{head}: {reason}"))
        self.mode = mode
        self.reason = reason

    def _reject(self, what: str, problem: str) -> FollowerOutput:
        self.rejected_inputs += 1
        self._out.notes.append(("rejected", f"rejected {what} sample: {problem}"))
        return self._out

    def _stop_streaming(self) -> None:
        self._stream.on = False
        self._land_at = None
        self._gap.active = False
        self._gap.end_after = None

    def _fence_centre(self) -> tuple[float, float] | None:
        """The geofence centre: the vehicle's home if it reports one (it survives a follower restart), else the
        take-off point the follower recorded (see the module docstring)."""
        v = self.vehicle
        if v is not None and v.home_x_m is not None and v.home_y_m is not None:
            return (v.home_x_m, v.home_y_m)
        return self._home_xy

    def _hold_here(self, z: float | None = None) -> None:
        """Target: hold the horizontal position where the vehicle comes to rest from here (zero velocity
        feed-forward), z, yaw held. In the air the point is carried _STOP_S along the present velocity: where a
        zero-velocity stop would end (PX4's measured 1 -> 0 m/s step: t63 0.72 s), so the hold never flies the
        vehicle back over its own braking distance (toward a target it was retreating from, say)."""
        v = self.vehicle
        z = -self.config.flight_height_m if z is None else z
        if v is None:
            self._set_target(vx=0.0, vy=0.0, z=z, yaw=self._stream.yaw_emitted or 0.0)
            return
        x, y = v.x_m, v.y_m
        if v.landed_state != "on_ground":
            dx, dy = v.vx_m_s * _STOP_S, v.vy_m_s * _STOP_S
            d, cap = math.hypot(dx, dy), self.config.max_speed_m_s * _STOP_S
            if d > cap:
                dx, dy = dx * cap / d, dy * cap / d
            x, y = x + dx, y + dy
        self._set_target(vx=0.0, vy=0.0, z=z, yaw=v.yaw_rad, x=x, y=y)

    def _in_flight_refusal(self, v: VehicleState) -> str:
        """Why a start must not take over this vehicle in the air ("" when it may)."""
        if not v.armed:
            return f"the vehicle is in the air ({v.landed_state}) but disarmed"
        if v.flight_mode in PILOT_MODES:
            return (f"the vehicle flies in {v.flight_mode}, a pilot's mode: the pilot has taken over (switch to Hold "
                    "to hand it back)")
        return ""

    def _start(self, now: float, source: str) -> str:
        self._startup.auto = False
        self._startup.auto_refusal = ""
        if self.mode in STARTED and self._stream.on:
            self._out.notes.append(("transition", f"start from {source} ignored: already {self.mode}"))
            return f"ignored: already {self.mode}"
        if self.mode == "hold" and self._stream.on:
            self.controller.reset()
            if self._uwb_fresh(now) and self._vehicle_fresh(now) and not self._gap.active:
                self._transition("resume", f"start from {source}: following again")
                return "accepted: following again"
            self._hover("resume_stale", "uwb", f"start from {source}: waiting for fresh UWB", now)
            return "accepted: hovering until the UWB is fresh, then following"
        v = self.vehicle
        if v is not None and _in_flight(v):
            why = self._in_flight_refusal(v)
            if why:
                self._startup.pending = False
                self._say(f"start from {source} refused: {why}")
                return f"refused: {why}"
        self._startup.pending = True
        self._say(f"start from {source}: waiting until ready")
        self._maybe_start(now)
        if self.mode == "arming":
            if self._startup.in_flight:
                return f"accepted: vehicle in the air in {v.flight_mode}: taking offboard, no arm, no take-off"
            return "accepted: starting (stream, offboard, arm, take-off)"
        if self._startup.pending:
            return f"accepted: start pending: {self._ready_why(now)}"
        return f"refused: {self.reason}"

    def _ready_why(self, now: float) -> str:
        why = self._vehicle_why(now)
        if why:
            return why
        if not self._uwb_fresh(now):
            return "no fresh UWB measurement"
        b = self.vehicle.battery_remaining_frac
        if b is not None and b < self.config.low_battery_frac:
            return f"battery low ({b:.0%})"
        return ""

    def _maybe_start(self, now: float) -> None:
        if not self._startup.pending:
            return
        why = self._ready_why(now)
        if why:
            self._say(f"start pending: {why}")
            return
        v = self.vehicle
        in_flight = _in_flight(v)
        if self._startup.auto and (in_flight or v.armed):
            self._startup.pending = self._startup.auto = False
            where = "in the air" if in_flight else "armed"
            self._startup.auto_refusal = (f"auto-start refused: the vehicle is already {where} (mode {v.flight_mode}); "
                                  "not taking it over, waiting for an operator start")
            self._say(self._startup.auto_refusal)
            return
        if in_flight:
            refusal = self._in_flight_refusal(v)
            if refusal:
                self._startup.pending = False
                self._say(f"start refused: {refusal}")
                return
        self._startup.pending = False
        self._startup.auto = False
        self.controller.reset()
        self._cmds.pending = None
        self._cmds.retry_at = None
        self._cmds.attempts = {}
        self._seen.battery_low = False
        self._seen.offboard = False
        self._seen.armed = False
        self._startup.took_off = in_flight
        self._startup.in_flight = in_flight
        self._land_at = None
        self._gap.active = False
        self._gap.end_after = None
        if not in_flight:
            if self._home_xy is None or not v.armed:
                self._home_xy = (v.x_m, v.y_m)  # the take-off point (unless the vehicle reports its home)
        elif self._home_xy is None:
            self._home_xy = (0.0, 0.0)  # a restart in the air: the local origin, PX4's take-off point
        self._startup.phase = "stream"
        self._startup.stream_start = now
        self._stream.on = True
        c = self.config
        if in_flight:
            self._hold_here(min(max(v.z_m, -c.geofence_ceiling_m), -c.geofence_floor_m))  # hold here, at this height
            msg = (f"vehicle already in the air ({v.flight_mode}, {-v.z_m:.2f} m): no arm, no take-off; streaming "
                   f"{c.stream_before_offboard_s:g} s, then offboard")
        else:
            self._hold_here()
            msg = f"ready: streaming setpoints {c.stream_before_offboard_s:g} s before offboard"
        self._stream.yaw_emitted = v.yaw_rad
        self._transition("start", msg)
        self._emit(now)

    def _airborne_started(self, now: float, why: str) -> None:
        """A start in the air has offboard: follow from the current height (no arm, no take-off)."""
        self._startup.phase = ""
        self._startup.took_off = True
        self.controller.reset()
        v = self.vehicle
        h = f"{-v.z_m:.2f} m" if v is not None else "the current height"
        if self._uwb_fresh(now) and self._vehicle_fresh(now):
            self._transition("in_air_fresh", f"{why}: following from {h} (no arm, no take-off)")
        else:
            self._hover("in_air_stale", "uwb", f"{why}: hovering at {h} until the UWB is fresh", now)

    def _abort_start_if_unready(self, now: float) -> bool:
        """Before offboard and before arm on the ground: data gone stale -> back to idle, start still pending."""
        why = self._ready_why(now)
        v = self.vehicle
        if not why or (v is not None and (v.armed or _airborne(v))):
            return False
        self._cmds.pending = None
        self._cmds.retry_at = None
        self._stop_streaming()
        self._startup.pending = True
        self._transition("start_unready", f"start-up stopped before arming: {why}; start pending")
        return True

    def _hover(self, event: MissionEvent, cause: HoverCause, reason: str, now: float) -> None:
        """Hover (``event`` leads there): hold the horizontal position where the hover began, at the flight
        height, yaw held."""
        self.controller.reset()
        self._hover_cause = cause
        self._hold_here()
        self._transition(event, reason)
        self._emit(now)

    def _enter_gap(self, why: str, now: float, brake: bool = True) -> None:
        """The vehicle state went stale while streaming: one stop setpoint, then none until a fresh state.

        The stop goes out only while the latest state is at most _BRAKE_MAX_AGE_S old: PX4 (which stops hearing
        us about when we stop hearing it) cannot have run its 1 s offboard-loss failsafe yet, so the stop cannot
        pull it back into OFFBOARD. Later (a stalled process, a clock jump) nothing is sent."""
        v = self.vehicle
        brake = brake and v is not None and now - v.stamp <= _BRAKE_MAX_AGE_S
        if brake and self.mode == "follow":
            t = self._stream.target
            z = t.get("z")
            self._set_target(vx=0.0, vy=0.0, z=-self.config.flight_height_m if z is None else z, yaw=t.get("yaw"))
            self._emit(now)
        elif brake:
            self._emit(now)
        self._gap.active = True
        self._gap.since = self.vehicle.stamp if self.vehicle is not None else now
        self._gap.end_after = None
        self._gap.count += 1
        self.controller.reset()
        reason = f"{why}: no setpoints until a fresh vehicle state"
        if self.mode == "follow":
            self._hover_cause = "vehicle"
            self._transition("stale", reason)
        else:
            self._say(reason)

    def _end_gap(self, now: float) -> None:
        """A fresh state after a gap, still OFFBOARD and armed (else the takeover checks acted): stream again."""
        self._gap.active = False
        self._gap.end_after = None
        v = self.vehicle
        dur = now - self._gap.since if self._gap.since is not None else 0.0
        if self.mode in HOLDING:
            z = self._stream.target.get("z")
            self._hold_here(z)  # hold where the vehicle is now, not where it was before the gap
        self._say(f"vehicle state fresh again after {dur:.2f} s, still {v.flight_mode}: streaming again")
        self._emit(now)

    def _check_resume(self, now: float) -> None:
        if self.mode == "hover" and self._hover_cause in _LOSS_CAUSES and self._stream.on and not self._gap.active:
            if self._uwb_fresh(now) and self._vehicle_fresh(now):
                self.controller.reset()
                self._transition("fresh", "UWB and vehicle state fresh again")

    def _to_pilot(self, reason: str, now: float) -> None:
        if self._fc_said is not None and now - self._fc_said[0] <= 2.0:
            reason += f" (flight controller: {self._fc_said[1][:80]})"
        self.controller.reset()
        self._stop_streaming()
        self._cmds.pending = None
        self._cmds.retry_at = None
        self._startup.pending = False
        self._transition("takeover", reason + "; not commanding until an operator sends start")

    def _hold(self, now: float, source: str) -> str:
        self._startup.pending = False
        if self.mode == "arming" and not (self.vehicle is not None and self.vehicle.armed) and not self._startup.in_flight:
            self._cmds.pending = None
            self._cmds.retry_at = None
            self._stop_streaming()
            self._transition("hold", f"hold from {source}: start-up stopped on the ground")
            return "accepted: start-up stopped on the ground"
        if self.mode in COMMANDING and self._stream.on:
            self.controller.reset()
            self._cmds.pending = None
            self._cmds.retry_at = None
            v = self.vehicle
            z = self._stream.target.get("z")
            if z is None or (self.mode in STARTING_UP and v is not None):
                z = -self.config.flight_height_m if v is None else min(max(v.z_m, -self.config.geofence_ceiling_m), 0.0)
            self._hold_here(z)  # where it is now (a take-off's climb stops where it is)
            self._transition("hold", f"hold from {source}: hovering")
            self._emit(now)
            gap = " (once the vehicle state is fresh again)" if self._gap.active else ""
            return f"accepted: hovering here{gap}"
        v = self.vehicle
        if self.mode == "landing" and v is not None and (v.armed or _airborne(v)):
            self._stop_streaming()
            self._send("hold", now)
            self._transition("hold", f"hold from {source}: landing stopped, flight controller asked to hold")
            return "accepted: landing stopped, flight controller asked to hold"
        was = self.mode
        self._transition("hold", f"hold from {source} in mode {self.mode}: nothing to command")
        return f"accepted: nothing to command in mode {was}; no start pending"

    def _land(self, now: float, reason: str) -> str:
        self._startup.pending = False
        self._cmds.retry_at = None
        self._land_at = None
        self._cmds.attempts.pop("land", None)
        self.controller.reset()
        v = self.vehicle
        flying = v is not None and (v.armed or _airborne(v))
        # after the arm was accepted the state may not show it yet: a follower flying the vehicle lands it
        flying = flying or (v is not None and self._stream.on and self.mode in FLYING)
        if not flying:
            self._cmds.pending = None
            self._stop_streaming()
            self._transition("land_on_ground", reason + "; on the ground, nothing to land")
            return "accepted: on the ground, nothing to land"
        if self._stream.on:  # keep a hover stream until the flight controller accepts the landing
            z = self._stream.target.get("z")
            self._hold_here(-self.config.flight_height_m if z is None else z)
            self._emit(now)
        self._transition("land", reason)
        self._send("land", now)
        return "accepted: landing"

    def _send(self, action: str, now: float) -> None:
        cid = self._cmds.next_id
        self._cmds.next_id += 1
        self._cmds.pending = _Pending(cid, action, now)
        self._out.commands.append(VehicleCommand(stamp=now, id=cid, action=action, source="follower"))

    def _on_accepted(self, action: str, now: float) -> None:
        self._cmds.attempts.pop(action, None)
        if action == "offboard" and self.mode == "arming":
            if self._startup.in_flight:
                self._airborne_started(now, "offboard accepted")
            elif not self._abort_start_if_unready(now):
                self._startup.phase = "arm"
                self._send("arm", now)
        elif action == "arm" and self.mode == "arming":
            self._startup.phase = ""
            self._startup.takeoff_start = now
            self._transition("armed", f"armed in offboard: taking off to {self.config.flight_height_m:g} m")
        elif action == "land" and self.mode == "landing":
            self._stop_streaming()  # the flight controller lands by itself now (AUTO.LAND)

    def _on_failed(self, action: str, why: str, now: float) -> None:
        c = self.config
        relevant = (action in ("offboard", "arm") and self.mode == "arming") or (action == "land" and self.mode == "landing")
        if not relevant:
            return
        n = self._cmds.attempts.get(action, 0) + 1
        self._cmds.attempts[action] = n
        if n <= c.command_retries:
            self._cmds.retry_at = now + c.command_retry_wait_s
            self._cmds.retry_action = action
            self._say(f"{action} {why}; retry {n}/{c.command_retries} in {c.command_retry_wait_s:g} s")
            return
        if action == "land":
            self._say(f"land {why}; gave up after {n} attempts, hovering (land by radio)")  # still landing
            return
        self._land(now, f"{action} {why}; gave up after {n} attempts")

    # --- setpoints ------------------------------------------------------------------------------------------
    def _set_target(self, vx: float | None, vy: float | None, z: float | None, yaw: float | None, x: float | None = None, y: float | None = None) -> None:
        self._stream.target = {"vx": vx, "vy": vy, "x": x, "y": y, "z": z, "yaw": yaw}

    def _apply(self, cmd: ControlCommand, now: float) -> None:
        """A control law's command through the safety limits into the target setpoint."""
        c = self.config
        v = self.vehicle
        d = cmd.diagnostics if cmd.diagnostics is not None else NO_DIAGNOSTICS
        self._diag_fields = self._status_fields(d)  # once per command, not per status
        vx, vy = cmd.vx_m_s, cmd.vy_m_s
        x, y = cmd.x_m, cmd.y_m
        if vx is None or vy is None or not (_float_ok(vx) and _float_ok(vy)):
            vx = vy = None
        if x is None or y is None or not (_float_ok(x) and _float_ok(y)):
            x = y = None
        if vx is None and x is None:
            vx, vy = 0.0, 0.0
        tx, ty = d.target_x_m, d.target_y_m
        bearing = None
        if _float_ok(tx) and _float_ok(ty) and (tx != v.x_m or ty != v.y_m):
            bearing = math.atan2(ty - v.y_m, tx - v.x_m)
        elif _float_ok(d.theta_rad):
            bearing = d.theta_rad
        rho = d.control_range_m  # the bubble: the range the law's command rests on
        if vx is not None:
            if bearing is not None and _float_ok(rho) and rho < c.min_distance_m:
                vx, vy = remove_approach(vx, vy, bearing)
            vx, vy = self._guarded(vx, vy, bearing, now)  # whatever the law says: the separation guard
            if self._peers:
                vx, vy = self._peer_guarded(vx, vy, now)
            vx, vy = clamp_speed(vx, vy, c.max_speed_m_s)
        if x is not None:
            if _float_ok(tx) and _float_ok(ty):
                x, y = push_out_of_bubble(x, y, tx, ty, c.min_distance_m)
            if self._home_xy is not None:
                x, y = clamp_to_circle(x, y, self._home_xy[0], self._home_xy[1], c.geofence_radius_m)
        z = cmd.z_m if _float_ok(cmd.z_m) else -c.flight_height_m
        z = min(max(z, -c.geofence_ceiling_m), -c.geofence_floor_m)
        yaw = cmd.yaw_rad if _float_ok(cmd.yaw_rad) else v.yaw_rad
        self._set_target(vx=vx, vy=vy, z=z, yaw=yaw, x=x, y=y)
        self._emit(now)

    def _emit(self, now: float) -> None:
        if self._gap.active:
            return  # no setpoint until a fresh vehicle state (see the module docstring)
        t = self._stream.target
        yaw = t.get("yaw")
        if yaw is not None:
            if self._stream.yaw_emitted is None or self._stream.last_emit_t is None:
                self._stream.yaw_emitted = yaw
            else:
                dt = min(max(now - self._stream.last_emit_t, 0.0), _YAW_DT_CAP_S)
                self._stream.yaw_emitted = limit_yaw_step(self._stream.yaw_emitted, yaw, self.config.max_yaw_rate_rad_s * dt)
            yaw = self._stream.yaw_emitted
        self._stream.last_emit_t = now
        sp = VehicleSetpoint(
            stamp=now, x_m=t.get("x"), y_m=t.get("y"), z_m=t.get("z"),
            vx_m_s=t.get("vx"), vy_m_s=t.get("vy"), yaw_rad=yaw, source="follower",
        )
        self._stream.last_sp = sp
        self._out.setpoint = sp

    # --- status ---------------------------------------------------------------------------------------------
    def _status(self, now: float) -> FollowerStatus:
        sp = self._stream.last_sp if self._stream.on and not self._gap.active else None
        age = self.measurement_age_s(now)
        vage = None if self.vehicle is None else now - self.vehicle.stamp
        return FollowerStatus(
            stamp=now,
            mode=self.mode,
            controller=self.controller_name,
            config=self.config.name,
            vx_cmd_m_s=None if sp is None else sp.vx_m_s,
            vy_cmd_m_s=None if sp is None else sp.vy_m_s,
            yaw_cmd_rad=None if sp is None else sp.yaw_rad,
            z_cmd_m=None if sp is None else sp.z_m,
            measurement_age_s=age if _float_ok(age) else None,
            vehicle_age_s=vage if _float_ok(vage) else None,
            reason=self.reason[:256],
            rejected_inputs=self.rejected_inputs,
            control_id=self.control_id,
            control_result=self.control_result,
            **self._diag_fields,
            **(self.separation.status(now) if self.mode == "follow" else {}),
            **self._peer_status(now),
        )

    @staticmethod
    def _status_fields(d: ControllerDiagnostics) -> dict[str, Any]:
        """The law's diagnostics as FollowerStatus fields: finite numbers within +-1e9 only (a law may fill numpy
        floats or nonsense), the covariance a 3-tuple of them, the integral speed a magnitude."""
        cov = d.target_cov_m2
        if not (isinstance(cov, (tuple, list)) and len(cov) == 3 and all(_float_ok(e) for e in cov)):
            cov = None
        integral_speed = _float_or_none(d.integral_speed_m_s)
        return {
            "planar_range_m": _float_or_none(d.measured_planar_range_m),
            "control_range_m": _float_or_none(d.control_range_m),
            "range_error_m": _float_or_none(d.range_error_m),
            "aoa_rad": _float_or_none(d.aoa_rad),
            "theta_rad": _float_or_none(d.theta_rad),
            "target_x_m": _float_or_none(d.target_x_m),
            "target_y_m": _float_or_none(d.target_y_m),
            "target_cov_m2": None if cov is None else tuple(float(e) for e in cov),
            "target_vx_m_s": _float_or_none(d.target_vx_m_s),
            "target_vy_m_s": _float_or_none(d.target_vy_m_s),
            "speed_cmd_m_s": _float_or_none(d.speed_cmd_m_s),
            "integral_speed_m_s": integral_speed if integral_speed is None or integral_speed >= 0.0 else None,
            "integral_sum_m": _float_or_none(d.integral_sum_m),
        }

    def _peer_status(self, now: float) -> dict[str, Any]:
        """peer_distance_m (whenever peers are known) and peer_guard (its last step while following)."""
        if not self._peers or self.vehicle is None:
            return {}
        out: dict[str, Any] = {}
        near = nearest_peer(self.vehicle, self._peers, now, self._peer_params.stale_s)
        if near is not None and _float_ok(near[1]):
            out["peer_distance_m"] = float(near[1])
        r = self._peer_reason
        if r is not None and self.mode == "follow" and now - r[0] <= GUARD_RESTART_S:
            out["peer_guard"] = r[1][:128]
        return out
