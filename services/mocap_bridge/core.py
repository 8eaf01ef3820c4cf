"""The mocap bridge's pure core: QTM frames in, TruthPose / VehicleVision samples out. No I/O, no clock.

Per frame (``on_frame(now, frame_time_s, bodies)``, bodies in QTM's order): each body is converted once
to world NED / FRD (services.mocap_bridge.frames); an untracked body (NaN) gives no sample. The world
origin is the drone's first tracked position ("first_pose", the paper's choice: the local frame starts
at the drone's pre-take-off position; attitude is not re-originated) or a fixed lab point ("fixed",
``origin_lab_m`` in the lab frame, m). Outputs: truth/vehicle and truth/target at the mocap rate,
vehicle/vision for the drone at most ``vision_rate_hz``. Velocities are finite differences over at
least ``velocity_window_s`` of mocap time.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections import Counter, deque
from typing import Sequence

import numpy as np

from schemas.truth import TruthPose
from schemas.vehicle import VehicleVision
from services.mocap_bridge.frames import lab_pose_to_ned, lab_position_to_ned, matrix_to_quat, resolve_body_convention, yaw_of


def parse_body_names(xml: bytes | str) -> list[str]:
    """The 6D body names, in stream order, from QTM's ``getparameters 6d`` XML."""
    text = xml.decode(errors="replace") if isinstance(xml, bytes) else xml
    root = ET.fromstring(text.strip().rstrip("\0"))
    names = []
    for sixd in root.iter("The_6D"):
        for body in sixd.findall("Body"):
            name = body.findtext("Name")
            if name is not None:
                names.append(name.strip())
    return names


class _Velocity:
    """Finite-difference velocity over at least ``window_s`` of mocap time (m/s, NED)."""

    def __init__(self, window_s: float) -> None:
        self.window_s = window_s
        self.hist: deque[tuple[float, np.ndarray]] = deque()

    def update(self, t: float, p: np.ndarray) -> np.ndarray | None:
        if self.hist and t <= self.hist[-1][0]:
            self.hist.clear()  # time went back (QTM restarted): start over
        self.hist.append((t, p))
        while len(self.hist) > 2 and t - self.hist[1][0] >= self.window_s:
            self.hist.popleft()
        t0, p0 = self.hist[0]
        if t - t0 < self.window_s or t - t0 > 10 * self.window_s:
            if t - t0 > 10 * self.window_s:  # a long gap (untracked): forget
                self.hist.clear()
                self.hist.append((t, p))
            return None
        return (p - p0) / (t - t0)

    def reset(self) -> None:
        self.hist.clear()


class MocapBridgeCore:
    """Converts QTM frames into samples. Topics returned: "truth/vehicle", "truth/target", "vehicle/vision"."""

    def __init__(self, drone_body: str = "drone", target_body: str | None = "target", lab_frame: str = "zup",
                 body_convention: str = "auto", origin: str = "first_pose", origin_lab_m: Sequence[float] = (0.0, 0.0, 0.0),
                 vision_rate_hz: float = 50.0, position_variance_m2: float = 1e-6, angle_variance_rad2: float = 1e-4,
                 velocity_window_s: float = 0.05) -> None:
        self.body_convention = resolve_body_convention(lab_frame, body_convention)
        if origin not in ("first_pose", "fixed"):
            raise ValueError(f"origin must be 'first_pose' or 'fixed', not {origin!r}")
        if vision_rate_hz <= 0:
            raise ValueError("vision_rate_hz must be > 0")
        self.drone_body = drone_body
        self.target_body = target_body or None
        self.lab_frame = lab_frame
        self.origin_mode = origin
        self.origin_ned: np.ndarray | None = lab_position_to_ned(origin_lab_m, lab_frame) if origin == "fixed" else None
        self.vision_period_s = 1.0 / vision_rate_hz
        self.pos_var = (position_variance_m2,) * 3
        self.ang_var = (angle_variance_rad2,) * 3
        self.index: dict[str, int] = {}
        self._last_vision: float | None = None
        self._vel = {"drone": _Velocity(velocity_window_s), "target": _Velocity(velocity_window_s)}
        self.counts: Counter = Counter()

    def set_body_names(self, names: Sequence[str]) -> list[str]:
        """Maps the stream's body order; returns the configured bodies QTM does not have."""
        self.index = {n: i for i, n in enumerate(names)}
        wanted = [self.drone_body] + ([self.target_body] if self.target_body else [])
        return [w for w in wanted if w not in self.index]

    def _pose(self, bodies, name: str | None):
        if name is None or name not in self.index or self.index[name] >= len(bodies):
            return None
        pos_mm, rot9 = bodies[self.index[name]]
        return lab_pose_to_ned(pos_mm, rot9, self.lab_frame, self.body_convention)

    def _truth(self, now: float, key: str, name: str, p: np.ndarray, r: np.ndarray, frame_time_s: float) -> TruthPose:
        q = matrix_to_quat(r)
        v = self._vel[key].update(frame_time_s, p)
        return TruthPose(
            stamp=now, x_m=float(p[0]), y_m=float(p[1]), z_m=float(p[2]), q=q, yaw_rad=yaw_of(r),
            vx_m_s=None if v is None else float(v[0]), vy_m_s=None if v is None else float(v[1]),
            vz_m_s=None if v is None else float(v[2]), body=name,
        )

    def on_frame(self, now: float, frame_time_s: float, bodies: Sequence[tuple[Sequence[float], Sequence[float]]]) -> list[tuple[str, object]]:
        """Samples for one frame. ``bodies``: (position mm, 9 rotation floats column-major) in QTM's order."""
        self.counts["frames"] += 1
        out: list[tuple[str, object]] = []
        drone = self._pose(bodies, self.drone_body)
        if drone is None:
            self.counts["drone_untracked"] += 1
        else:
            p, r = drone
            if self.origin_ned is None:  # first_pose: the drone's first tracked position is the origin
                self.origin_ned = p.copy()
                self.counts["origin_set"] += 1
            p = p - self.origin_ned
            truth = self._truth(now, "drone", self.drone_body, p, r, frame_time_s)
            out.append(("truth/vehicle", truth))
            if self._last_vision is None or now - self._last_vision >= 0.95 * self.vision_period_s or now < self._last_vision:
                self._last_vision = now
                out.append(("vehicle/vision", VehicleVision(
                    stamp=now, x_m=truth.x_m, y_m=truth.y_m, z_m=truth.z_m, q=truth.q,
                    position_variance_m2=self.pos_var, angle_variance_rad2=self.ang_var, reset_counter=0)))
        if self.target_body:
            tgt = self._pose(bodies, self.target_body)
            if tgt is None:
                self.counts["target_untracked"] += 1
            elif self.origin_ned is None:
                self.counts["target_before_origin"] += 1  # no origin yet: a target sample would be in no frame
            else:
                p, r = tgt
                out.append(("truth/target", self._truth(now, "target", self.target_body, p - self.origin_ned, r, frame_time_s)))
        for topic, _ in out:
            self.counts[topic] += 1
        return out
