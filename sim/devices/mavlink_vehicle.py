"""A MAVLink vehicle that speaks PX4's dialect on UDP, backed by the simulated VehicleModel.

What it does, as real PX4 (shared/reference/px4-mavlink.md, px4-sih-response.md): HEARTBEAT 1 Hz (autopilot
12, type 2, PX4 custom_mode / base_mode / system_status from the model); a COMMAND_ACK for every COMMAND_LONG
(the model's acks, so PX4's double ack comes through); the model's status_text events as STATUSTEXT (only after a
GCS-type HEARTBEAT from the peer, split in 50-character chunks); offboard setpoints into the model (the
proof of life; the model runs the offboard-loss failsafe); telemetry at PX4's default rates, changed by
SET_MESSAGE_INTERVAL; GLOBAL_POSITION_INT and HOME_POSITION from a configured origin; AUTOPILOT_VERSION;
the simulator's ground truth as PX4 SITL (SIH) sends it when asked (HIL_STATE_QUATERNION: the model's truth,
lat / lon / alt about the estimate's origin, which GPS_GLOBAL_ORIGIN gives; both off until requested);
the parameter protocol on the model's params dict with PX4's byte-packed integers; NAV_TAKEOFF / NAV_LAND.

``service(t)`` is called by the world after each step (t in s on the world's time base). No clock of its
own; ``run_emulator_thread`` is a small wall-clock runner for tests and tools.
"""

from __future__ import annotations

import collections
import logging
import sys
import math
import os
import threading
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from schemas.vehicle import VehicleEvent, VehicleSetpoint  # noqa: E402
from services.geometry import euler_from_quat  # noqa: E402
from services.px4_gateway.commands import MAV_RESULT_CODES  # noqa: E402
from sim.devices import px4_wire as W  # noqa: E402

log = logging.getLogger("uwbf.sim.mavlink_vehicle")

ML = mavutil.mavlink
EARTH_RADIUS_M = 6_378_137.0
DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default origin (lat deg, lon deg, alt m AMSL)

# message id -> default interval (s), PX4 onboard/API link defaults (0 = off)
DEFAULT_INTERVALS_S: dict[int, float] = {
    ML.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    ML.MAVLINK_MSG_ID_SYS_STATUS: 0.2,
    ML.MAVLINK_MSG_ID_ATTITUDE: 0.01,
    ML.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.02,
    ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0 / 30.0,
    ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.02,
    ML.MAVLINK_MSG_ID_ODOMETRY: 1.0 / 30.0,
    ML.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.2,
    ML.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
    ML.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 0.0,  # SIH's ground truth: only when asked
    ML.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.0,  # the estimate's origin: on request (PX4 also resends it on a change)
}
STREAMABLE = set(DEFAULT_INTERVALS_S) | {ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION}
NO_STATE = (ML.MAVLINK_MSG_ID_HEARTBEAT, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION, ML.MAVLINK_MSG_ID_HOME_POSITION,
            ML.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, ML.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)
# PX4 parameters that the navigator / clients use but the vehicle model does not carry (PX4 defaults)
EXTRA_PARAMS: dict[str, float | int] = {
    "MIS_TAKEOFF_ALT": 2.5,  # m above home, NAV_TAKEOFF without an altitude
    "SYS_AUTOSTART": 10040,  # the SIH quadrotor airframe
    "MAV_SYS_ID": 1,
    "MAV_COMP_ID": 1,
    "NAV_DLL_ACT": 0,
    "NAV_RCL_ACT": 2,
    "COM_RC_IN_MODE": 1,
    "SYS_HITL": 0,
}
CAPABILITIES = (
    ML.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | ML.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | ML.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | ML.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | ML.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | ML.MAV_PROTOCOL_CAPABILITY_FTP
    | ML.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | ML.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | ML.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | ML.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | ML.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | ML.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
PX4_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | 255  # 1.16.0, FIRMWARE_VERSION_TYPE_OFFICIAL
# HEARTBEAT base_mode of an AUTO mode, disarmed (PX4 SIH: 0x1d)
AUTO_BASE_MODE = (ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | ML.MAV_MODE_FLAG_STABILIZE_ENABLED | ML.MAV_MODE_FLAG_GUIDED_ENABLED
                  | ML.MAV_MODE_FLAG_AUTO_ENABLED)


def ned_to_global(home: tuple[float, float, float], x: float, y: float, z: float) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) of a local NED point around ``home`` (flat earth, fine for a few km)."""
    lat0, lon0, alt0 = home
    lat = lat0 + math.degrees(x / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(y / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - z


def _result_acks(outcome) -> list[int]:
    """The acks of a model's CommandOutcome: its own, else the MAV_RESULT of its result (failed if unknown)."""
    return list(getattr(outcome, "acks", None) or [MAV_RESULT_CODES.get(outcome.result, ML.MAV_RESULT_FAILED)])


class MavlinkVehicleEmulator:
    """PX4 over MAVLink on a UDP link, driven by a VehicleModel (see module docstring)."""

    def __init__(self, vehicle: Any, connect: str = "udpout:127.0.0.1:14540", home: tuple[float, float, float] = DEFAULT_HOME,
                 system_id: int = 1, component_id: int = 1, drain_events: bool = True) -> None:
        self.vehicle = vehicle
        self.home = tuple(float(v) for v in home)
        self.system_id = system_id
        self.component_id = component_id
        self.drain = drain_events
        self.conn = mavutil.mavlink_connection(connect, source_system=system_id, source_component=component_id)
        self.intervals: dict[int, float] = dict(DEFAULT_INTERVALS_S)
        self.extra_params: dict[str, float | int] = {k: v for k, v in EXTRA_PARAMS.items() if k not in vehicle.params}
        self._next_due: dict[int, float] = {}
        self._t_boot: float | None = None
        self._t = 0.0
        self.gcs_seen = False
        self.text_id = 0
        self.peer_heartbeats = 0
        self.received: dict[str, int] = {}
        self.commands: list[tuple[float, int, list[int]]] = []  # (t, command, acks sent)
        self.setpoints = 0
        self.bad_setpoints = 0
        self.setpoint_log: collections.deque = collections.deque(maxlen=5000)  # (t, type_mask, x, y, z, vx, vy, vz, yaw, yaw_rate)
        self.vision_count = 0
        self.last_vision = None
        self.sent_texts: list[tuple[int, str]] = []
        self._takeoff: dict | None = None
        self._pending_reasons: list[tuple[float, str, str]] = []  # (t, reason, result) of commands this step
        self._closed = False
        self._was_armed = bool(getattr(vehicle, "armed", False))
        self._log_n = 0  # PX4's logger: a new .ulg at each arming (SDLOG_MODE 0)
        self._home_sent: tuple | None = None

    # --- helpers -------------------------------------------------------------------------------------------
    @property
    def mav(self):
        return self.conn.mav

    def boot_ms(self, t: float) -> int:
        return int(max(0.0, t - (self._t_boot or 0.0)) * 1000) & 0xFFFFFFFF

    def _params(self) -> dict:
        """Every parameter: the model's (live: the model reads them) and the emulator's own extras."""
        merged = dict(self.extra_params)
        merged.update(self.vehicle.params)
        return merged

    def _store_for(self, name: str) -> dict | None:
        if name in self.vehicle.params:
            return self.vehicle.params
        if name in self.extra_params:
            return self.extra_params
        return None

    def _status(self) -> int:
        ss = getattr(self.vehicle, "system_status", None)
        if ss is not None:
            return int(ss)
        return ML.MAV_STATE_ACTIVE if self.vehicle.armed else ML.MAV_STATE_STANDBY

    def _mode_name(self) -> str:
        return str(getattr(self.vehicle, "mode", ""))

    # --- the world's entry point -----------------------------------------------------------------------
    def service(self, t: float, events: list[VehicleEvent] | None = None) -> None:
        """Handles everything received, the model's events (drained here unless ``events`` is given), due telemetry."""
        if self._closed:
            return
        if self._t_boot is None:
            self._t_boot = t
        self._t = t
        for _ in range(500):
            try:
                msg = self.conn.recv_msg()
            except OSError:
                break
            if msg is None:
                break
            try:
                self.handle(msg, t)
            except Exception:  # a peer's odd message must never stop the vehicle
                log.exception("failed to handle %s", msg.get_type())
        self._takeoff_tick(t)
        self._events(t, events)
        self._home_changed(t)
        self._telemetry(t)

    def close(self) -> None:
        self._closed = True
        try:
            self.conn.close()
        except Exception:
            pass

    # --- incoming ----------------------------------------------------------------------------------------
    def handle(self, msg, t: float) -> None:
        kind = msg.get_type()
        self.received[kind] = self.received.get(kind, 0) + 1
        if kind == "HEARTBEAT":
            self.peer_heartbeats += 1
            if msg.type == ML.MAV_TYPE_GCS:
                self.gcs_seen = True
        elif kind == "COMMAND_LONG":
            if msg.target_system in (0, self.system_id):
                self.on_command(msg, t)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.target_system in (0, self.system_id):
                self.on_setpoint(msg, t)
        elif kind == "PARAM_REQUEST_LIST":
            if msg.target_system in (0, self.system_id):
                for i, name in enumerate(sorted(self._params())):
                    self.send_param(name, i)
        elif kind == "PARAM_REQUEST_READ":
            if msg.target_system in (0, self.system_id):
                names = sorted(self._params())
                name = W.param_name(msg.param_id)
                if msg.param_index >= 0 and msg.param_index < len(names) and not name:
                    name = names[msg.param_index]
                if name in self._params():
                    self.send_param(name, names.index(name))
        elif kind == "PARAM_SET":
            if msg.target_system in (0, self.system_id):
                self.on_param_set(msg)
        elif kind == "ODOMETRY":
            self.vision_count += 1
            self.last_vision = msg

    def on_setpoint(self, msg, t: float) -> None:
        self.setpoint_log.append((t, msg.type_mask, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.yaw, msg.yaw_rate))
        if msg.coordinate_frame != ML.MAV_FRAME_LOCAL_NED:
            self.bad_setpoints += 1
            return
        sp = W.setpoint_from_target(msg.type_mask, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.yaw, msg.yaw_rate, stamp=t)
        if sp is None:
            self.bad_setpoints += 1  # PX4 rejects it: not a proof of life either
            return
        self.setpoints += 1
        if self._takeoff is not None:
            return  # AUTO.TAKEOFF flies its own setpoints
        self.vehicle.apply_setpoint(t, sp)

    def on_param_set(self, msg) -> None:
        name = W.param_name(msg.param_id)
        params = self._store_for(name)
        if params is None:
            return  # PX4 answers nothing for an unknown parameter
        if msg.param_type in W.INT_PARAM_TYPES:
            params[name] = W.int_from_wire(msg.param_value)
        elif isinstance(params[name], int) and not isinstance(params[name], bool):
            params[name] = int(round(msg.param_value))
        else:
            params[name] = float(msg.param_value)
        self.send_param(name, sorted(self._params()).index(name))

    def send_param(self, name: str, index: int) -> None:
        params = self._params()
        value, ptype = W.param_to_wire(params[name])
        self.mav.param_value_send(name.encode()[:16], value, ptype, len(params), index)

    def ack(self, msg, result: int) -> None:
        self.mav.command_ack_send(msg.command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    def on_command(self, msg, t: float) -> None:
        cmd = msg.command
        acks: list[int] = []
        if cmd == ML.MAV_CMD_COMPONENT_ARM_DISARM:
            acks = self._model_command(t, "arm" if msg.param1 >= 0.5 else "disarm")
        elif cmd == ML.MAV_CMD_DO_SET_MODE:
            acks = self._set_mode(t, msg)
        elif cmd == ML.MAV_CMD_NAV_LAND:
            self._takeoff = None
            acks = self._model_command(t, "land")
        elif cmd == ML.MAV_CMD_NAV_TAKEOFF:
            acks = self._start_takeoff(t, msg.param7)
        elif cmd == ML.MAV_CMD_SET_MESSAGE_INTERVAL:
            acks = [self._set_interval(int(msg.param1), msg.param2, t)]
        elif cmd == ML.MAV_CMD_REQUEST_MESSAGE:
            mid = int(msg.param1)
            if mid in STREAMABLE:
                self._ack_and_send(msg, t, mid)
                return
            acks = [ML.MAV_RESULT_UNSUPPORTED]
        elif cmd == ML.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack_and_send(msg, t, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return
        elif cmd == ML.MAV_CMD_GET_HOME_POSITION:
            self._ack_and_send(msg, t, ML.MAVLINK_MSG_ID_HOME_POSITION)
            return
        else:
            acks = [ML.MAV_RESULT_UNSUPPORTED]
        for a in acks:
            self.ack(msg, a)
        self.commands.append((t, cmd, list(acks)))

    def _ack_and_send(self, msg, t: float, mid: int) -> None:
        """Accepts a request for one message, then sends it."""
        self.ack(msg, ML.MAV_RESULT_ACCEPTED)
        self._send_message(mid, t)
        self.commands.append((t, msg.command, [ML.MAV_RESULT_ACCEPTED]))

    def _model_command(self, t: float, action: str) -> list[int]:
        """Runs a command on the model; its STATUSTEXTs come from the model's status_text events."""
        return _result_acks(self.vehicle.command(t, action))

    def _set_mode(self, t: float, msg) -> list[int]:
        main, sub = int(msg.param2), int(msg.param3)
        if not int(msg.param1) & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return [ML.MAV_RESULT_UNSUPPORTED]
        if main == W.MAIN_OFFBOARD:
            return self._model_command(t, "offboard")
        if main == W.MAIN_AUTO and sub == W.SUB_LOITER:
            self._takeoff = None
            return self._model_command(t, "hold")
        if main == W.MAIN_AUTO and sub == W.SUB_LAND:
            self._takeoff = None
            return self._model_command(t, "land")
        if main == W.MAIN_AUTO and sub == W.SUB_TAKEOFF:
            return self._start_takeoff(t, math.nan)
        name = W.mode_name(main, sub)
        if name is None:
            return [ML.MAV_RESULT_DENIED]
        try:
            return self._model_command(t, name.lower())
        except Exception:
            return [ML.MAV_RESULT_UNSUPPORTED]

    def _start_takeoff(self, t: float, alt_amsl: float) -> list[int]:
        """NAV_TAKEOFF: climb to ``alt_amsl`` (NaN: MIS_TAKEOFF_ALT, 2.5 m above home), then Hold.

        A model with its own ``takeoff(t, height_m)`` does it; otherwise the emulator plays PX4's navigator:
        it flies the model in offboard with a position setpoint above the current point, shows AUTO.TAKEOFF,
        and switches to Hold once within 0.15 m of the height (PX4's own take-off also ends in Hold)."""
        veh = self.vehicle
        rel = float(self._params().get("MIS_TAKEOFF_ALT", 2.5))
        if alt_amsl is not None and math.isfinite(alt_amsl):
            rel = alt_amsl - self.home[2]
        takeoff = getattr(veh, "takeoff", None)
        if takeoff is not None:
            outcome = takeoff(t, rel)
            reason = getattr(outcome, "reason", "") or ""
            if reason:
                self._pending_reasons.append((t, reason, outcome.result))
            return _result_acks(outcome)
        if not veh.armed:
            self._pending_reasons.append((t, "Takeoff denied: vehicle not armed", "temporarily_rejected"))
            return [ML.MAV_RESULT_TEMPORARILY_REJECTED]
        if rel <= 0.0 or not math.isfinite(rel):
            return [ML.MAV_RESULT_DENIED]
        st = veh.state_estimate(t)
        ground = float(getattr(veh, "ground_z_m", st.z_m))
        sp = VehicleSetpoint(stamp=max(0.0, t), x_m=st.x_m, y_m=st.y_m, z_m=ground - rel, yaw_rad=st.yaw_rad, source="takeoff")
        veh.apply_setpoint(t, sp)
        outcome = veh.command(t, "offboard")
        if outcome.result != "accepted":
            return _result_acks(outcome)
        self._takeoff = {"sp": sp, "z": ground - rel, "last": t}
        return [ML.MAV_RESULT_ACCEPTED]

    def _takeoff_tick(self, t: float) -> None:
        tk = self._takeoff
        if tk is None:
            return
        veh = self.vehicle
        if not veh.armed or str(veh.mode) != "OFFBOARD":
            self._takeoff = None  # disarmed, failsafe or another mode chosen
            return
        if t - tk["last"] >= 0.1:  # the navigator's own 10 Hz setpoints
            tk["last"] = t
            veh.apply_setpoint(t, VehicleSetpoint(stamp=max(0.0, t), x_m=tk["sp"].x_m, y_m=tk["sp"].y_m, z_m=tk["z"],
                                                  yaw_rad=tk["sp"].yaw_rad, source="takeoff"))
        if str(veh.landed_state) == "in_air" and abs(veh.state_estimate(t).z_m - tk["z"]) < 0.15:
            self._takeoff = None
            veh.command(t, "hold")

    def _custom_and_base_mode(self) -> tuple[int, int]:
        veh = self.vehicle
        if self._takeoff is not None:
            return W.custom_mode(W.MAIN_AUTO, W.SUB_TAKEOFF), AUTO_BASE_MODE | (ML.MAV_MODE_FLAG_SAFETY_ARMED if veh.armed else 0)
        return int(veh.custom_mode), int(veh.base_mode)

    def _set_interval(self, mid: int, interval_us: float, t: float) -> int:
        if mid not in DEFAULT_INTERVALS_S:
            return ML.MAV_RESULT_UNSUPPORTED if mid not in STREAMABLE else ML.MAV_RESULT_ACCEPTED
        if interval_us < 0:
            self.intervals[mid] = 0.0
        elif interval_us == 0:
            self.intervals[mid] = DEFAULT_INTERVALS_S[mid]
        else:
            self.intervals[mid] = interval_us / 1e6
        self._next_due[mid] = t
        return ML.MAV_RESULT_ACCEPTED

    # --- events -> STATUSTEXT -----------------------------------------------------------------------------
    def _events(self, t: float, events: list[VehicleEvent] | None) -> None:
        if events is None:
            events = self.vehicle.drain_events() if self.drain else []
        texts: list[tuple[int, str]] = []
        for ev in events:  # PX4 says only its status texts ("Failsafe activated" is one); modes are in the HEARTBEAT
            if ev.kind == "status_text" and ev.text:
                texts.append((ev.severity if ev.severity is not None else 6, ev.text))
        for _, reason, result in self._pending_reasons:
            if not any(reason == txt for _, txt in texts):
                texts.append((6 if result == "accepted" else 2, reason))
        self._pending_reasons.clear()
        armed = bool(self.vehicle.armed)
        if armed and not self._was_armed:
            # PX4's logger starts a log at arming and says so (without a real-time clock it names it sessNNN/logNNN)
            self._log_n += 1
            texts.append((6, f"[logger] ./log/sess001/log{self._log_n:03d}.ulg"))
        self._was_armed = armed
        for sev, text in texts:
            self.statustext(sev, text)

    def statustext(self, severity: int, text: str) -> None:
        """Sends a STATUSTEXT (chunked as PX4 does) if the peer announced itself as a GCS."""
        self.sent_texts.append((severity, text))
        if not self.gcs_seen:
            return
        raw = text.encode("utf-8", "replace")
        if len(raw) <= 50:
            self.mav.statustext_send(severity, raw)
            return
        self.text_id = (self.text_id % 65535) + 1
        for i in range(0, len(raw), 50):
            self.mav.statustext_send(severity, raw[i:i + 50], self.text_id, i // 50)
        if len(raw) % 50 == 0:
            self.mav.statustext_send(severity, b"", self.text_id, len(raw) // 50)

    # --- telemetry ---------------------------------------------------------------------------------------
    def _home(self) -> tuple[float, float, float] | None:
        """The model's home (local NED, m) if PX4 would send HOME_POSITION: it does only with a global position
        (home.valid_hpos), so a vehicle without one (indoors, no GPS) sends none."""
        vp = getattr(self.vehicle, "vehicle_params", None)
        if vp is not None and not getattr(vp, "has_global_position", True):
            return None
        home = getattr(self.vehicle, "home_ned", None)
        return None if home is None else tuple(float(v) for v in home)

    def _has_global(self) -> bool:
        vp = getattr(self.vehicle, "vehicle_params", None)
        return vp is None or bool(getattr(vp, "has_global_position", True))

    def _home_changed(self, t: float) -> None:
        """A new home (set at arming) goes out at once, then at the stream's interval."""
        home = self._home()
        if home is not None and home != self._home_sent and self.intervals.get(ML.MAVLINK_MSG_ID_HOME_POSITION, 0) > 0:
            self._send_message(ML.MAVLINK_MSG_ID_HOME_POSITION, t)

    def _telemetry(self, t: float) -> None:
        due = []
        for mid, interval in self.intervals.items():
            if interval <= 0:
                continue
            nxt = self._next_due.get(mid, t)
            if t >= nxt - 1e-9:
                due.append(mid)
                nxt += interval
                if nxt <= t:
                    nxt = t + interval
                self._next_due[mid] = nxt
        if not due:
            return
        state = self.vehicle.state_estimate(t) if any(m not in NO_STATE for m in due) else None
        for mid in due:
            self._send_message(mid, t, state)

    def _send_message(self, mid: int, t: float, state=None) -> None:
        veh = self.vehicle
        if state is None and mid not in NO_STATE:
            state = veh.state_estimate(t)
        ms = self.boot_ms(t)
        mav = self.mav
        if mid == ML.MAVLINK_MSG_ID_HEARTBEAT:
            custom, base = self._custom_and_base_mode()
            mav.heartbeat_send(ML.MAV_TYPE_QUADROTOR, ML.MAV_AUTOPILOT_PX4, base, custom, self._status())
        elif mid == ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            mav.local_position_ned_send(ms, state.x_m, state.y_m, state.z_m, state.vx_m_s, state.vy_m_s, state.vz_m_s)
        elif mid == ML.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch, yaw = euler_from_quat(state.q)
            mav.attitude_send(ms, roll, pitch, yaw, 0.0, 0.0, 0.0)
        elif mid == ML.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            w, x, y, z = state.q
            mav.attitude_quaternion_send(ms, w, x, y, z, 0.0, 0.0, 0.0)
        elif mid == ML.MAVLINK_MSG_ID_ODOMETRY:
            nan = math.nan
            cov = [nan] + [0.0] * 20
            mav.odometry_send(int(max(0.0, t - (self._t_boot or 0.0)) * 1e6), ML.MAV_FRAME_LOCAL_NED, ML.MAV_FRAME_BODY_FRD,
                              state.x_m, state.y_m, state.z_m, list(state.q), state.vx_m_s, state.vy_m_s, state.vz_m_s,
                              0.0, 0.0, 0.0, cov, cov, 0, ML.MAV_ESTIMATOR_TYPE_VIO, 100)
        elif mid == ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = ned_to_global(self.home, state.x_m, state.y_m, state.z_m)
            hdg = int(round(math.degrees(state.yaw_rad) % 360.0 * 100)) % 36000
            mav.global_position_int_send(ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                         int(round(-state.z_m * 1000)), _cm(state.vx_m_s), _cm(state.vy_m_s), _cm(state.vz_m_s), hdg)
        elif mid == ML.MAVLINK_MSG_ID_HOME_POSITION:
            home = self._home()
            if home is None:
                return  # no global home: PX4 sends no HOME_POSITION
            self._home_sent = home
            lat, lon, alt = ned_to_global(self.home, *home)
            mav.home_position_send(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)), home[0], home[1], home[2],
                                   [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(max(0.0, t - (self._t_boot or 0.0)) * 1e6))
        elif mid == ML.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            landed = getattr(ML, "MAV_LANDED_STATE_" + str(veh.landed_state).upper(), ML.MAV_LANDED_STATE_UNDEFINED)
            mav.extended_sys_state_send(ML.MAV_VTOL_STATE_UNDEFINED, landed)
        elif mid == ML.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = 0x0020FC2F  # gyro, accel, mag, baro, GPS, AHRS, motors, ... (PX4-like)
            frac = state.battery_remaining_frac
            volts = state.battery_voltage_v
            mav.sys_status_send(sensors, sensors, sensors, 200, 0xFFFF if volts is None else int(volts * 1000), -1,
                                -1 if frac is None else int(round(frac * 100)), 0, 0, 0, 0, 0, 0)
        elif mid == ML.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
            if not self._has_global():
                return
            tr = veh.truth(t)  # the model's true pose, in its local NED (the estimate's frame: origin self.home)
            lat, lon, alt = W.reproject(self.home, tr.x_m, tr.y_m, tr.z_m)
            vx, vy, vz = (0.0 if v is None else v for v in (tr.vx_m_s, tr.vy_m_s, tr.vz_m_s))
            mav.hil_state_quaternion_send(int(max(0.0, t - (self._t_boot or 0.0)) * 1e6), list(tr.q), 0.0, 0.0, 0.0,
                                          int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                          _cm(vx), _cm(vy), _cm(vz), 0, 0, 0, 0, 0)
        elif mid == ML.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            if not self._has_global():
                return  # PX4 sends it only once its estimate has a global position
            mav.gps_global_origin_send(int(round(self.home[0] * 1e7)), int(round(self.home[1] * 1e7)), int(round(self.home[2] * 1000)),
                                       int(max(0.0, t - (self._t_boot or 0.0)) * 1e6))
        elif mid == ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            mav.autopilot_version_send(CAPABILITIES, PX4_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1)


def _cm(v: float) -> int:
    return int(max(-32767, min(32767, round(v * 100))))


class EmulatorThread:
    """Steps a VehicleModel at ``rate_hz`` on the wall clock and services its MAVLink emulator (tests, tools).

    ``lock`` is held while stepping: hold it to read or change the model from another thread.
    """

    def __init__(self, vehicle: Any, connect: str, home: tuple[float, float, float] = DEFAULT_HOME, rate_hz: float = 100.0, **kw) -> None:
        self.vehicle = vehicle
        self.emu = MavlinkVehicleEmulator(vehicle, connect=connect, home=home, **kw)
        self.dt = 1.0 / rate_hz
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self.t = 0.0
        self._thread = threading.Thread(target=self._run, name="mavlink-vehicle", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        start = time.monotonic()
        while not self._stop.is_set():
            with self.lock:
                self.vehicle.step(self.t, self.dt)
                self.t += self.dt
                self.emu.service(self.t)
            delay = start + self.t - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            elif delay < -0.5:  # far behind (a loaded machine): do not try to catch up in a burst
                start = time.monotonic() - self.t

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.emu.close()

    def __enter__(self) -> "EmulatorThread":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def run_emulator_thread(vehicle: Any, connect: str = "udpout:127.0.0.1:14540", home: tuple[float, float, float] = DEFAULT_HOME,
                        rate_hz: float = 100.0, **kw) -> EmulatorThread:
    """Starts an EmulatorThread (call ``.stop()`` when done)."""
    return EmulatorThread(vehicle, connect, home, rate_hz, **kw)


def main(argv: list[str] | None = None) -> int:
    """`python -m sim.devices.mavlink_vehicle`: a simulated PX4 on UDP for a gateway or a ground station."""
    import argparse
    import signal

    from sim.vehicle import VehicleModel, VehicleParams

    ap = argparse.ArgumentParser(prog="python -m sim.devices.mavlink_vehicle", description=main.__doc__.split(": ", 1)[1])
    ap.add_argument("--connect", default="udpout:127.0.0.1:14540", help="pymavlink link (default udpout:127.0.0.1:14540, PX4 SITL's API port)")
    ap.add_argument("--home", default=",".join(str(v) for v in DEFAULT_HOME), help="origin lat,lon,alt_m (default PX4 SITL's)")
    ap.add_argument("--rate-hz", type=float, default=100.0, help="model steps per second (default 100)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="a PX4 parameter, e.g. COM_OBL_RC_ACT=4 (repeatable)")
    ap.add_argument("--scenario", default=None, help="take the vehicle (its [vehicle] table: estimate grade, PX4 parameters, start point) and seed from this scenario")
    ap.add_argument("--seed", type=int, default=None, help="random seed of the estimate walk (default: the scenario's, else 0)")
    ap.add_argument("--estimate", choices=["mocap", "gps"], default=None, help="estimate grade: mocap (mm noise) or gps (slow walk); default: the scenario's, else mocap")
    a = ap.parse_args(argv)
    try:
        home = tuple(float(v) for v in a.home.split(","))
        if len(home) != 3:
            raise ValueError
    except ValueError:
        print(f"--home: {a.home!r} is not lat,lon,alt_m", file=sys.stderr)
        return 2
    seed = 0
    if a.scenario is not None:
        from sim.evaluate import resolve
        from sim.scenarios import ScenarioError

        try:
            sc = resolve(a.scenario)
            params = VehicleParams.from_cfg(sc.vehicle)
        except (ScenarioError, ValueError) as exc:
            print(f"--scenario: {exc}", file=sys.stderr)
            return 2
        seed = sc.seed
    else:
        params = VehicleParams()
    if a.estimate is not None:
        params.estimate = a.estimate
    if a.seed is not None:
        seed = a.seed
    for item in a.param:
        name, sep, value = item.partition("=")
        try:
            num = float(value)
        except ValueError:
            num = None
        if not sep or num is None or not name.isupper():
            print(f"--param: {item!r} is not NAME=NUMBER", file=sys.stderr)
            return 2
        params.px4[name] = int(num) if num.is_integer() and "." not in value else num
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname).1s %(name)s: %(message)s")
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    import numpy as np

    th = run_emulator_thread(VehicleModel(params, np.random.default_rng(seed)), a.connect, home, a.rate_hz)
    log.info("simulated PX4 on %s (origin %s, estimate %s, seed %d)", a.connect, home, params.estimate, seed)
    try:
        stop.wait()
    finally:
        th.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
