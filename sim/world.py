"""The simulated world: vehicle model + target + UWB sensor stepped together at a fixed dt. Pure.

``World(scenario, seed)`` owns the three parts, each with its own random stream derived from the seed
(numpy SeedSequence), so a run is reproducible per seed whatever the caller does with the outputs. One of
several vehicles in one simulation (sim/fleet.py) is ``World(scenario, seed, vehicle_index=k,
offset_ned_m=d)``: its drone starts and its target moves displaced by ``d`` in the same world NED frame, and
its three streams are the seed's child ``2 + k`` spawned once more (vehicle 0's are the seed's children
0-2, exactly those of a single-vehicle run).
``world.step()`` advances physics by ``dt_s`` (0.01 s) and returns what is due at the new time: the UWB block
(every 0.1 s, block index counting from 1), the vehicle's published state and the truth (50 Hz), and the
vehicle's events. Setpoints and commands go to the vehicle model; a command's result comes back as a
VehicleEvent of kind ``command_result`` carrying the command's id. Time is the world's own (s since the
scenario's start); nothing here reads a clock or does I/O.

Frames: world NED (origin at the drone's take-off point), body FRD. The UWB antenna sits
``antenna_height_m`` above the flight controller along body -z (it tilts with the body), and the sensor sees
the body's full attitude, except with ``aoa_geometry = "planar"`` (the paper's simulated sensor,
AoA = atan2(dy, dx) - yaw), where it is given the heading only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from schemas import TruthPose, UwbMeasurement, VehicleCommand, VehicleEvent, VehicleSetpoint, VehicleState
from services.geometry import quat_from_euler
from sim.scenarios import Scenario


def follower_config(scenario: Scenario):
    """The scenario's FollowerConfig: its preset (or file) with the scenario's [follower] overrides."""
    from services.follower.config import load_preset

    cfg = load_preset(scenario.config)
    over = scenario.follower_overrides
    return cfg.with_overrides(over) if over else cfg


def quat_rotate_xyz(q, vx: float, vy: float, vz: float) -> tuple[float, float, float]:
    """(vx, vy, vz) (body FRD) rotated by the unit quaternion ``q`` (w, x, y, z; body -> NED), in plain floats."""
    w, x, y, z = q
    # t = 2 q_vec x v ; v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx)


def quat_rotate(q, v: np.ndarray) -> np.ndarray:
    """``quat_rotate_xyz`` of a numpy vector."""
    return np.array(quat_rotate_xyz(q, *v))


def _pose_floats_of(target):
    """The target's pose as plain floats ((x, y, z) m, (vx, vy, vz) m/s, yaw rad), NED: its own
    ``pose_floats`` if it has one, else its numpy ``pose`` converted."""
    fn = getattr(target, "pose_floats", None)
    if fn is not None:
        return fn

    def pose_floats(t: float):
        pos, vel, yaw = target.pose(t)
        return tuple(pos.tolist()), tuple(vel.tolist()), float(yaw)

    return pose_floats


def _displaced(pose_floats, offset_ned_m: tuple[float, float, float]):
    """``pose_floats`` of a target moved by ``offset_ned_m`` (m, world NED); velocity and heading unchanged."""
    ox, oy, oz = offset_ned_m

    def moved(t: float):
        (x, y, z), vel, yaw = pose_floats(t)
        return (x + ox, y + oy, z + oz), vel, yaw

    return moved


class WorldOutput:
    """What is due after one step, stamped ``t`` (s): events; state and truth (50 Hz); the UWB block (10 Hz:
    ``uwb_due``, and ``uwb`` = what the module reported, None for a dropout)."""

    __slots__ = ("t", "events", "state", "truth_vehicle", "truth_target", "uwb_due", "uwb")

    def __init__(self, t: float, events: list[VehicleEvent]) -> None:
        self.t = t
        self.events = events
        self.state: VehicleState | None = None
        self.truth_vehicle: TruthPose | None = None
        self.truth_target: TruthPose | None = None
        self.uwb_due = False
        self.uwb: UwbMeasurement | None = None


def _vehicle_params(table: dict[str, Any], offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    from sim.vehicle import VehicleParams

    table = dict(table or {})
    if any(offset_ned_m):
        start = table.get("initial_position_ned_m", (0.0, 0.0, 0.0))
        if isinstance(start, (list, tuple)) and len(start) == 3:  # a bad one is reported by VehicleParams.check
            table["initial_position_ned_m"] = tuple(float(a) + float(b) for a, b in zip(start, offset_ned_m))
    if hasattr(VehicleParams, "from_cfg"):
        return VehicleParams.from_cfg(table)
    return VehicleParams(**table)


class World:
    """Vehicle + target + sensor of one scenario and seed, stepped at ``dt_s``."""

    def __init__(
        self,
        scenario: Scenario,
        seed: int | None = None,
        dt_s: float = 0.01,
        state_period_s: float = 0.02,
        uwb_period_s: float = 0.1,
        antenna_height_m: float | None = None,
        tag_height_m: float | None = None,
        follower_cfg=None,
        vehicle_index: int = 0,
        offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        from sim.sensors import build_uwb_sensor
        from sim.targets import build_target
        from sim.vehicle import VehicleModel

        self.scenario = scenario
        self.seed = scenario.seed if seed is None else int(seed)
        self.dt_s = float(dt_s)
        self._state_every = max(1, round(state_period_s / dt_s))
        self.uwb_every_steps = max(1, round(float(scenario.sensor.get("block_period_s", uwb_period_s)) / dt_s))  # steps per UWB block
        fcfg = follower_cfg
        if fcfg is None and (antenna_height_m is None or tag_height_m is None):
            fcfg = follower_config(scenario)
        sensor_cfg = dict(scenario.sensor)
        target_cfg = dict(scenario.target)
        if antenna_height_m is None:
            antenna_height_m = float(sensor_cfg.get("antenna_height_m", fcfg.antenna_height_m))
        if tag_height_m is None:
            tag_height_m = float(target_cfg.get("tag_height_m", sensor_cfg.get("tag_height_m", fcfg.tag_height_m)))
        target_cfg.setdefault("tag_height_m", tag_height_m)
        self.antenna_height_m = float(antenna_height_m)
        # the paper's simulated sensor read AoA = atan2(dy, dx) - yaw: with aoa_geometry "planar" the sensor
        # is given the heading only (no roll / pitch), so the body's tilt in turns does not bias the angle
        self._yaw_only_attitude = sensor_cfg.get("aoa_geometry") == "planar"
        if vehicle_index < 0:
            raise ValueError(f"vehicle_index must be >= 0, not {vehicle_index}")
        self.vehicle_index = int(vehicle_index)
        self.offset_ned_m = tuple(float(v) for v in offset_ned_m)
        ss = np.random.SeedSequence(self.seed)
        if vehicle_index > 0:
            ss = np.random.SeedSequence(self.seed, spawn_key=(2 + self.vehicle_index,))
        rv, rt, rs = (np.random.default_rng(s) for s in ss.spawn(3))
        self.vehicle = VehicleModel(_vehicle_params(scenario.vehicle, self.offset_ned_m), rv)
        self.target = build_target(target_cfg, rt)
        self.sensor = build_uwb_sensor(sensor_cfg, rs)
        self._pose_floats = _pose_floats_of(self.target)
        if any(self.offset_ned_m):
            self._pose_floats = _displaced(self._pose_floats, self.offset_ned_m)
        self._pose_t: float | None = None
        self._pose = None
        self.n = 0  # steps taken
        self.block = 0  # UWB block index of the last block
        self.t = 0.0

    @property
    def duration_s(self) -> float:
        return self.scenario.duration_s

    @property
    def done(self) -> bool:
        return self.t >= self.scenario.duration_s - 1e-9

    # --- inputs ------------------------------------------------------------------------------------------
    def apply_setpoint(self, sp: VehicleSetpoint) -> None:
        """A setpoint arriving now (proof of life for offboard)."""
        self.vehicle.apply_setpoint(self.t, sp)

    def command(self, cmd: VehicleCommand) -> list[VehicleEvent]:
        """Executes a command now; returns its result event (kind command_result, with the id) and any
        events the vehicle raised meanwhile (mode changes, status texts)."""
        outcome = self.vehicle.command(self.t, cmd.action)
        ev = VehicleEvent(
            stamp=self.t,
            kind="command_result",
            command_id=cmd.id,
            action=cmd.action,
            result=outcome.result,
            text=(outcome.reason or "")[:256],
        )
        return [ev, *self.vehicle.drain_events()]

    # --- stepping ----------------------------------------------------------------------------------------
    def step(self) -> WorldOutput:
        """Advances by one dt; returns what is due at the new time."""
        veh = self.vehicle
        veh.step(self.t, self.dt_s)
        n = self.n = self.n + 1
        t = self.t = n * self.dt_s
        out = WorldOutput(t, veh.drain_events())
        if n % self._state_every == 0:
            out.state = veh.state_estimate(t)
            out.truth_vehicle = veh.truth(t)
            out.truth_target = self.target_truth(t)
        if n % self.uwb_every_steps == 0:
            self.block += 1
            out.uwb_due = True
            out.uwb = self.measure(t)
        return out

    def _target_pose(self, t: float):
        """The target's pose at ``t`` in plain floats ((x, y, z) m, (vx, vy, vz) m/s, yaw rad; NED), computed
        once per time (truth and the UWB block share it)."""
        if self._pose_t != t:
            self._pose = self._pose_floats(t)
            self._pose_t = t
        return self._pose

    def target_truth(self, t: float) -> TruthPose:
        (x, y, z), (vx, vy, vz), yaw = self._target_pose(t)
        return TruthPose(stamp=t, x_m=x, y_m=y, z_m=z, q=quat_from_euler(0.0, 0.0, yaw), yaw_rad=yaw,
                         vx_m_s=vx, vy_m_s=vy, vz_m_s=vz, body="target")

    def antenna_position(self) -> np.ndarray:
        """The antenna's true position, NED (m): the drone raised by the antenna height along body -z."""
        return np.array(self._antenna_xyz())

    def _antenna_xyz(self) -> tuple[float, float, float]:
        """``antenna_position`` in plain floats."""
        veh = self.vehicle
        x, y, z = veh.position_xyz
        if self.antenna_height_m == 0.0:
            return x, y, z
        dx, dy, dz = quat_rotate_xyz(veh.q, 0.0, 0.0, -self.antenna_height_m)
        return x + dx, y + dy, z + dz

    def measure(self, t: float) -> UwbMeasurement | None:
        pos, _vel, yaw = self._target_pose(t)
        q = quat_from_euler(0.0, 0.0, float(self.vehicle.yaw_rad)) if self._yaw_only_attitude else self.vehicle.q
        return self.sensor.measure(t, self.block, self._antenna_xyz(), q, pos, yaw)
