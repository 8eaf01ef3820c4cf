"""Logging of each message type to a Rerun recording: the pure-ish part of the viewer.

``SceneLogger(rec).log(key, msg, wall_s)`` turns one decoded sample into Rerun entities (no Zenoh, no clock:
the receive wall time comes as an argument). Frames: world = local NED (m), body = FRD; the 3-D view uses
ViewCoordinates RIGHT_HAND_Z_DOWN. Timelines: ``sim_time`` (the sample's own ``stamp``, s, as a duration:
simulation time in simulation, UTC seconds on hardware) and ``wall`` (receive time, UTC timestamp).

The plots' scalars are gathered and sent as one column per plot (``rr.send_columns``) once ``plot_batch_s`` of
receive time has passed, or when the caller calls ``flush_plots()`` (at a pause and before closing): one Rerun
call per plot instead of one per value. Everything else is logged as it comes.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np
import rerun as rr

from schemas import (
    FollowerControl,
    FollowerStatus,
    Message,
    TruthPose,
    UwbMeasurement,
    VehicleCommand,
    VehicleEvent,
    VehicleSetpoint,
    VehicleState,
    VehicleVision,
)
from schemas.keys import parse_key
from services.viewer.paths import WORLD, VehiclePaths

DEFAULT_PLOT_BATCH_S = 0.5  # plots half a second behind the 3-D view read as live
AOA_GUIDE_DEG = 15.0  # the paper's +-15 deg cone where the UWB angle is good

DRONE_COLOR = (40, 120, 255)
TARGET_COLOR = (255, 140, 0)
ESTIMATE_COLOR = (220, 30, 200)
RAY_COLOR = (0, 200, 120)
GUIDE_COLOR = (150, 150, 150)


def _level(severity: int | None) -> str:
    """Rerun text-log level of a MAV_SEVERITY (0 emergency .. 7 debug)."""
    if severity is None:
        return rr.TextLogLevel.INFO
    if severity <= 2:
        return rr.TextLogLevel.CRITICAL
    if severity == 3:
        return rr.TextLogLevel.ERROR
    if severity == 4:
        return rr.TextLogLevel.WARN
    if severity == 7:
        return rr.TextLogLevel.DEBUG
    return rr.TextLogLevel.INFO


@dataclass
class _Vehicle:
    paths: VehiclePaths
    state: VehicleState | None = None
    target: TruthPose | None = None
    follower_mode: str | None = None
    flight_mode: str | None = None
    armed: bool | None = None
    drone_trail: collections.deque = field(default_factory=collections.deque)
    target_trail: collections.deque = field(default_factory=collections.deque)
    drone_trail_logged_at: float | None = None
    target_trail_logged_at: float | None = None


@dataclass
class SceneStats:
    logged: collections.Counter = field(default_factory=collections.Counter)  # message type -> samples logged
    skipped: collections.Counter = field(default_factory=collections.Counter)  # key topic -> samples not shown

    def as_dict(self) -> dict:
        return {"logged": dict(self.logged), "skipped": dict(self.skipped)}


class SceneLogger:
    """Logs samples of every vehicle to ``rec``.

    trail_points: points kept per trail; trail_period_s: at most one trail update per this much sample time;
    aoa_sign, aoa_offset_rad: the UWB mounting used to draw the ray (bearing = yaw + sign * AoA + offset);
    plot_batch_s: receive time over which plot values are gathered before they are sent (0: each one at once).
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        trail_points: int = 600,
        trail_period_s: float = 0.2,
        aoa_sign: float = 1.0,
        aoa_offset_rad: float = 0.0,
        plot_batch_s: float = 0.0,
    ) -> None:
        self.rec = rec
        self.trail_points = trail_points
        self.trail_period_s = trail_period_s
        self.aoa_sign = aoa_sign
        self.aoa_offset_rad = aoa_offset_rad
        self.plot_batch_s = plot_batch_s
        self.vehicles: dict[str, _Vehicle] = {}
        self.stats = SceneStats()
        self._stamp = 0.0
        self._wall = 0.0
        self._plots: dict[str, tuple[list[float], list[float], list[float]]] = {}  # path -> stamps, walls, values
        self._plots_since: float | None = None  # receive time of the oldest value not sent
        rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)

    # --- set-up of a newly seen vehicle ------------------------------------------------------------------
    def _vehicle(self, name: str) -> _Vehicle:
        v = self.vehicles.get(name)
        if v is not None:
            return v
        p = VehiclePaths(name)
        v = self.vehicles[name] = _Vehicle(p, drone_trail=collections.deque(maxlen=self.trail_points),
                                           target_trail=collections.deque(maxlen=self.trail_points))
        rec = self.rec
        rec.log(p.drone_body, rr.Boxes3D(half_sizes=[[0.125, 0.125, 0.04]], colors=[DRONE_COLOR], labels=[name]), static=True)
        rec.log(p.drone_heading, rr.Arrows3D(vectors=[[0.5, 0.0, 0.0]], colors=[DRONE_COLOR]), static=True)
        series = {
            p.range_measured: ("range measured (slant)", (120, 120, 255)),
            p.range_planar: ("planar range rho*", DRONE_COLOR),
            p.range_wanted: ("wanted distance", (0, 0, 0)),
            p.aoa_measured: ("AoA measured", RAY_COLOR),
            p.aoa_plus15: ("+15 deg", GUIDE_COLOR),
            p.aoa_minus15: ("-15 deg", GUIDE_COLOR),
            p.height_actual: ("height", DRONE_COLOR),
            p.height_wanted: ("wanted height", (0, 0, 0)),
            p.error_x: ("x error (estimate - truth)", (220, 60, 60)),
            p.error_y: ("y error (estimate - truth)", (60, 160, 60)),
            p.speed_cmd: ("commanded speed V_s", DRONE_COLOR),
        }
        for path, (label, color) in series.items():
            rec.log(path, rr.SeriesLines(names=[label], colors=[color], widths=[1.5]), static=True)
        # styles once (static): the samples then carry only positions, which keeps logging cheap
        rec.log(p.drone_truth, rr.Points3D.from_fields(radii=[0.03], colors=[(90, 90, 90)]), static=True)
        rec.log(p.target_truth, rr.Points3D.from_fields(radii=[0.08], colors=[TARGET_COLOR], labels=["target"]), static=True)
        rec.log(p.target_estimate, rr.Points3D.from_fields(radii=[0.06], colors=[ESTIMATE_COLOR], labels=["estimate"]), static=True)
        rec.log(p.uwb_ray, rr.Arrows3D.from_fields(colors=[RAY_COLOR], radii=[0.01]), static=True)
        rec.log(p.velocity_cmd, rr.Arrows3D.from_fields(colors=[(255, 60, 60)]), static=True)
        rec.log(p.drone_trail, rr.LineStrips3D.from_fields(colors=[DRONE_COLOR], radii=[0.01]), static=True)
        rec.log(p.target_trail, rr.LineStrips3D.from_fields(colors=[TARGET_COLOR], radii=[0.01]), static=True)
        return v

    # --- entry point -------------------------------------------------------------------------------------
    def log(self, key: str, msg: Message, wall_s: float) -> bool:
        """Logs one sample received on ``key`` at UTC ``wall_s``; returns False if it is not shown."""
        try:
            parsed = parse_key(key)
        except ValueError:
            self.stats.skipped[key] += 1
            return False
        if parsed.vehicle is None:
            self.stats.skipped[parsed.topic] += 1
            return False
        v = self._vehicle(parsed.vehicle)
        if self._plots_since is not None and wall_s - self._plots_since >= self.plot_batch_s:
            self.flush_plots()
        self._stamp, self._wall = float(msg.stamp), float(wall_s)
        self.rec.set_time("sim_time", duration=self._stamp)
        self.rec.set_time("wall", timestamp=self._wall)
        topic = parsed.topic
        if isinstance(msg, VehicleState):
            self._state(v, msg)
        elif isinstance(msg, TruthPose):
            if topic == "truth/target":
                self._target_truth(v, msg)
            else:
                self.rec.log(v.paths.drone_truth, rr.Points3D([[msg.x_m, msg.y_m, msg.z_m]]))
        elif isinstance(msg, UwbMeasurement):
            self._uwb(v, msg)
        elif isinstance(msg, FollowerStatus):
            self._status(v, msg)
        elif isinstance(msg, VehicleCommand):
            self.rec.log(v.paths.log_commands, rr.TextLog(f"command #{msg.id} {msg.action} (from {msg.source})", level=rr.TextLogLevel.INFO))
        elif isinstance(msg, FollowerControl):
            self.rec.log(v.paths.log_commands, rr.TextLog(f"operator request {msg.action} (from {msg.source})", level=rr.TextLogLevel.INFO))
        elif isinstance(msg, VehicleEvent):
            self._event(v, msg)
        elif isinstance(msg, (VehicleSetpoint, VehicleVision)):
            self.stats.skipped[topic] += 1  # the follower's status carries the commanded values
            return False
        else:
            self.stats.skipped[topic] += 1
            return False
        self.stats.logged[type(msg).TYPE_NAME] += 1
        return True

    # --- plots ---------------------------------------------------------------------------------------------
    def _scalar(self, path: str, value: float) -> None:
        """One plot value at the current sample's times (sent by flush_plots)."""
        if self.plot_batch_s <= 0.0:
            self.rec.log(path, rr.Scalars([value]))
            return
        col = self._plots.get(path)
        if col is None:
            col = self._plots[path] = ([], [], [])
        col[0].append(self._stamp)
        col[1].append(self._wall)
        col[2].append(value)
        if self._plots_since is None:
            self._plots_since = self._wall

    def flush_plots(self) -> None:
        """Sends the plot values gathered so far, one column per plot."""
        for path, (stamps, walls, values) in self._plots.items():
            # numpy columns: Rerun converts a list element by element (100 values: 5 ms as lists, 0.5 ms as arrays)
            self.rec.send_columns(path, indexes=[rr.TimeColumn("sim_time", duration=np.asarray(stamps)), rr.TimeColumn("wall", timestamp=np.asarray(walls))],
                                  columns=rr.Scalars.columns(scalars=np.asarray(values)))
        self._plots.clear()
        self._plots_since = None

    # --- per message type --------------------------------------------------------------------------------
    def _state(self, v: _Vehicle, s: VehicleState) -> None:
        p = v.paths
        w, x, y, z = s.q
        self.rec.log(p.drone, rr.Transform3D(translation=[s.x_m, s.y_m, s.z_m], quaternion=rr.Quaternion(xyzw=[x, y, z, w])))
        self._scalar(p.height_actual, -s.z_m)
        v.drone_trail.append((s.x_m, s.y_m, s.z_m))
        if v.drone_trail_logged_at is None or s.stamp - v.drone_trail_logged_at >= self.trail_period_s or s.stamp < v.drone_trail_logged_at:
            v.drone_trail_logged_at = s.stamp
            if len(v.drone_trail) >= 2:
                self.rec.log(p.drone_trail, rr.LineStrips3D([list(v.drone_trail)]))
        if s.flight_mode != v.flight_mode or s.armed != v.armed:
            if v.flight_mode is not None:
                self.rec.log(p.log_vehicle, rr.TextLog(f"flight mode {s.flight_mode}, {'armed' if s.armed else 'disarmed'}, {s.landed_state}", level=rr.TextLogLevel.INFO))
            v.flight_mode, v.armed = s.flight_mode, s.armed
        v.state = s

    def _target_truth(self, v: _Vehicle, t: TruthPose) -> None:
        p = v.paths
        self.rec.log(p.target_truth, rr.Points3D([[t.x_m, t.y_m, t.z_m]]))
        v.target_trail.append((t.x_m, t.y_m, t.z_m))
        if v.target_trail_logged_at is None or t.stamp - v.target_trail_logged_at >= self.trail_period_s or t.stamp < v.target_trail_logged_at:
            v.target_trail_logged_at = t.stamp
            if len(v.target_trail) >= 2:
                self.rec.log(p.target_trail, rr.LineStrips3D([list(v.target_trail)]))
        v.target = t

    def _uwb(self, v: _Vehicle, m: UwbMeasurement) -> None:
        p = v.paths
        if m.range_m is not None:
            self._scalar(p.range_measured, m.range_m)
        if m.aoa_rad is not None:
            self._scalar(p.aoa_measured, math.degrees(m.aoa_rad))
            self._scalar(p.aoa_plus15, AOA_GUIDE_DEG)
            self._scalar(p.aoa_minus15, -AOA_GUIDE_DEG)
        s = v.state
        if s is not None and m.range_m is not None and m.aoa_rad is not None:
            bearing = s.yaw_rad + self.aoa_sign * m.aoa_rad + self.aoa_offset_rad  # NED, + clockwise (eq. 8)
            # drop to the tag's height when the truth knows it; else a horizontal ray
            dz = (v.target.z_m - s.z_m) if v.target is not None else 0.0
            dz = max(-m.range_m, min(m.range_m, dz))
            horizontal = math.sqrt(max(m.range_m**2 - dz**2, 0.0))
            vec = [horizontal * math.cos(bearing), horizontal * math.sin(bearing), dz]
            self.rec.log(p.uwb_ray, rr.Arrows3D(origins=[[s.x_m, s.y_m, s.z_m]], vectors=[vec]))
        if m.status != "ok":
            self.rec.log(p.log_vehicle, rr.TextLog(f"UWB block {m.block} status {m.status}", level=rr.TextLogLevel.WARN))

    def _status(self, v: _Vehicle, st: FollowerStatus) -> None:
        p = v.paths
        if st.planar_range_m is not None:
            self._scalar(p.range_planar, st.planar_range_m)
        if st.control_range_m is not None and st.range_error_m is not None:
            # range_error_m is taken against the range the law controlled on (the uwbf law's is the tracker's)
            self._scalar(p.range_wanted, st.control_range_m - st.range_error_m)
        if st.z_cmd_m is not None:
            self._scalar(p.height_wanted, -st.z_cmd_m)
        if st.speed_cmd_m_s is not None:
            self._scalar(p.speed_cmd, st.speed_cmd_m_s)
        if st.target_x_m is not None and st.target_y_m is not None:
            z = v.target.z_m if v.target is not None else 0.0
            self.rec.log(p.target_estimate, rr.Points3D([[st.target_x_m, st.target_y_m, z]]))
            if v.target is not None:
                self._scalar(p.error_x, st.target_x_m - v.target.x_m)
                self._scalar(p.error_y, st.target_y_m - v.target.y_m)
        if st.vx_cmd_m_s is not None and st.vy_cmd_m_s is not None and v.state is not None:
            s = v.state
            self.rec.log(p.velocity_cmd, rr.Arrows3D(origins=[[s.x_m, s.y_m, s.z_m]], vectors=[[st.vx_cmd_m_s, st.vy_cmd_m_s, 0.0]]))
        if st.mode != v.follower_mode:
            text = f"follower mode {v.follower_mode or '-'} -> {st.mode}" + (f": {st.reason}" if st.reason else "")
            self.rec.log(p.log_follower, rr.TextLog(text, level=rr.TextLogLevel.INFO))
            v.follower_mode = st.mode

    def _event(self, v: _Vehicle, e: VehicleEvent) -> None:
        if e.kind == "command_result":
            ok = e.result in ("accepted", "in_progress")
            text = f"command #{e.command_id} {e.action}: {e.result}" + (f" ({e.text})" if e.text else "")
            level = rr.TextLogLevel.INFO if ok else rr.TextLogLevel.WARN
        else:
            text = f"{e.kind}: {e.text}"
            level = _level(e.severity) if e.kind == "status_text" else (rr.TextLogLevel.WARN if e.kind in ("failsafe", "setpoint_refused") else rr.TextLogLevel.INFO)
        self.rec.log(v.paths.log_events, rr.TextLog(text, level=level))
