"""PX4 telemetry -> VehicleState and VehicleEvents (pure: messages and time in, samples out).

Inputs are decoded pymavlink messages (anything with the MAVLink field names as attributes and
``get_type()``); ``now`` is the gateway's clock (s). Frames: local NED, body FRD, yaw 0 north clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from schemas.vehicle import VehicleEvent, VehicleState
from services.geometry import euler_from_quat, quat_from_euler, wrap_pi
from services.px4_gateway.modes import decode_custom_mode

STATUSTEXT_CHUNK = 50

# EXTENDED_SYS_STATE.landed_state -> schemas LandedState (MAV_LANDED_STATE_IN_AIR -> "in_air")
LANDED_STATES: dict[int, str] = {code: e.name.removeprefix("MAV_LANDED_STATE_").lower()
                                 for code, e in mavlink.enums["MAV_LANDED_STATE"].items() if not e.name.endswith("_ENUM_END")}


class StatusTextAssembler:
    """Joins STATUSTEXT chunks (MAVLink 2 ``id`` / ``chunk_seq``; a chunk shorter than 50 chars ends a text)."""

    def __init__(self, flush_after_s: float = 0.5) -> None:
        self._parts: dict[int, tuple[float, int, list[str]]] = {}
        self.flush_after_s = flush_after_s

    def add(self, now: float, severity: int, text: str, text_id: int = 0) -> tuple[int, str] | None:
        """A complete (severity, text) or None while chunks are outstanding."""
        text = (text or "").split("\x00", 1)[0]
        raw_len = len(text)
        if not text_id:
            return severity, text.strip()
        _, sev, parts = self._parts.get(text_id, (now, severity, []))
        parts.append(text)
        if raw_len < STATUSTEXT_CHUNK:
            self._parts.pop(text_id, None)
            return sev, "".join(parts).strip()
        self._parts[text_id] = (now, sev, parts)
        return None

    def flush(self, now: float) -> list[tuple[int, str]]:
        """Texts whose last chunk never came (after ``flush_after_s``)."""
        out = []
        for k, (t0, sev, parts) in list(self._parts.items()):
            if now - t0 >= self.flush_after_s:
                out.append((sev, "".join(parts).strip()))
                del self._parts[k]
        return out


@dataclass
class _Pos:
    t: float
    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float


class TelemetryAssembler:
    """Keeps the newest of each telemetry message and builds VehicleState; reports mode and link changes."""

    def __init__(self, target_system: int = 1, link_timeout_s: float = 3.0, position_timeout_s: float = 0.5) -> None:
        self.target_system = target_system
        self.link_timeout_s = link_timeout_s
        self.position_timeout_s = position_timeout_s
        self.last_heartbeat: float | None = None
        self.link_ok = False
        self.ever_connected = False
        self.custom_mode: int | None = None
        self.base_mode = 0
        self.system_status = 0
        self.mode = "UNKNOWN"
        self.armed = False
        self.landed_state = "undefined"
        self.battery_frac: float | None = None
        self.battery_v: float | None = None
        self._pos: _Pos | None = None
        self._att: tuple[float, float, float, float] | None = None  # t, roll, pitch, yaw
        self._q: tuple[float, tuple[float, float, float, float]] | None = None
        self.texts = StatusTextAssembler()
        self.counts: dict[str, int] = {}
        # home (local NED, m): PX4's HOME_POSITION; until one arrives, the position at an arming the gateway saw
        # (disarmed -> armed: never a vehicle found armed, which may be airborne); PX4 sends HOME_POSITION only
        # with a global position (valid_hpos), so indoors the arming position is what there is
        self.home: tuple[float, float, float] | None = None
        self.home_source: str | None = None  # "home_position" | "armed"
        self._armed_known = False

    # --- inputs ----------------------------------------------------------------------------------------
    def is_autopilot_heartbeat(self, msg) -> bool:
        try:
            src = msg.get_srcSystem()
        except AttributeError:
            src = self.target_system
        return src == self.target_system and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID and msg.type != mavlink.MAV_TYPE_GCS

    def on_message(self, msg, now: float) -> list[VehicleEvent]:
        """Feeds one message; returns the events it causes (mode change, link restored, status text)."""
        kind = msg.get_type()
        self.counts[kind] = self.counts.get(kind, 0) + 1
        events: list[VehicleEvent] = []
        if kind == "HEARTBEAT":
            if not self.is_autopilot_heartbeat(msg):
                return events
            if not self.link_ok:
                self.link_ok = True
                events.append(VehicleEvent(stamp=now, kind="link", text="restored" if self.ever_connected else "connected", severity=6))
                self.ever_connected = True
            self.last_heartbeat = now
            self.base_mode = int(msg.base_mode)
            self.system_status = int(msg.system_status)
            armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            if armed and not self.armed and self._armed_known and self.home_source != "home_position":
                p = self._pos
                if p is not None and all(math.isfinite(v) for v in (p.x, p.y, p.z)):
                    self.home = (p.x, p.y, p.z)
                    self.home_source = "armed"
            self.armed = armed
            self._armed_known = True
            if msg.custom_mode != self.custom_mode:
                self.custom_mode = int(msg.custom_mode)
                old, self.mode = self.mode, decode_custom_mode(msg.custom_mode)
                if old != self.mode:
                    events.append(VehicleEvent(stamp=now, kind="mode_change", text=self.mode, severity=6))
        elif kind == "LOCAL_POSITION_NED":
            self._pos = _Pos(now, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        elif kind == "HOME_POSITION":
            vals = (float(msg.x), float(msg.y), float(msg.z))
            if all(math.isfinite(v) for v in vals):
                self.home = vals
                self.home_source = "home_position"
        elif kind == "ATTITUDE":
            self._att = (now, msg.roll, msg.pitch, msg.yaw)
        elif kind == "ATTITUDE_QUATERNION":
            self._q = (now, (msg.q1, msg.q2, msg.q3, msg.q4))
        elif kind == "EXTENDED_SYS_STATE":
            self.landed_state = LANDED_STATES.get(int(msg.landed_state), "undefined")
        elif kind == "SYS_STATUS":
            self.battery_frac = None if msg.battery_remaining < 0 else min(1.0, msg.battery_remaining / 100.0)
            self.battery_v = None if msg.voltage_battery in (0xFFFF, 0) else min(100.0, msg.voltage_battery / 1000.0)
        elif kind == "STATUSTEXT":
            done = self.texts.add(now, int(msg.severity), msg.text, int(getattr(msg, "id", 0) or 0))
            if done is not None:
                events.extend(self._text_events(now, *done))
        return events

    def _text_events(self, now: float, severity: int, text: str) -> list[VehicleEvent]:
        text = text[:256]
        out = [VehicleEvent(stamp=now, kind="status_text", severity=max(0, min(7, severity)), text=text)]
        if text.lower().startswith("failsafe"):
            out.append(VehicleEvent(stamp=now, kind="failsafe", severity=max(0, min(7, severity)), text=text))
        return out

    def check(self, now: float) -> list[VehicleEvent]:
        """Periodic: link timeout, overdue STATUSTEXT chunks."""
        events: list[VehicleEvent] = []
        for sev, text in self.texts.flush(now):
            events.extend(self._text_events(now, sev, text))
        if self.link_ok and self.last_heartbeat is not None and now - self.last_heartbeat > self.link_timeout_s:
            self.link_ok = False
            events.append(VehicleEvent(stamp=now, kind="link", severity=2, text=f"lost: no HEARTBEAT for {now - self.last_heartbeat:.1f} s"))
        return events

    # --- output ----------------------------------------------------------------------------------------
    def state(self, now: float) -> VehicleState | None:
        """The newest state (stamp: arrival of the newest position), or None before the first position."""
        p = self._pos
        if p is None:
            return None
        vals = (p.x, p.y, p.z, p.vx, p.vy, p.vz)
        if not all(math.isfinite(v) for v in vals):
            return None
        q = None
        if self._q is not None and now - self._q[0] < 0.5 and all(math.isfinite(c) for c in self._q[1]):
            q = self._q[1]
            n = math.sqrt(sum(c * c for c in q))
            q = tuple(c / n for c in q) if n > 0 else None
        roll = pitch = yaw = 0.0
        if q is not None:
            roll, pitch, yaw = euler_from_quat(q)
        elif self._att is not None and all(math.isfinite(v) for v in self._att[1:]):
            _, roll, pitch, yaw = self._att
            q = quat_from_euler(roll, pitch, yaw)
        if q is None:
            q = (1.0, 0.0, 0.0, 0.0)
        return VehicleState(
            stamp=max(0.0, p.t), x_m=p.x, y_m=p.y, z_m=p.z, vx_m_s=p.vx, vy_m_s=p.vy, vz_m_s=p.vz,
            q=tuple(float(c) for c in q), roll_rad=roll, pitch_rad=pitch, yaw_rad=wrap_pi(yaw),
            armed=self.armed, flight_mode=self.mode[:48], landed_state=self.landed_state,  # type: ignore[arg-type]
            battery_remaining_frac=self.battery_frac, battery_voltage_v=self.battery_v,
            position_valid=self.link_ok and now - p.t < self.position_timeout_s, link_ok=self.link_ok,
            home_x_m=None if self.home is None else self.home[0], home_y_m=None if self.home is None else self.home[1],
            home_z_m=None if self.home is None else self.home[2],
        )
