"""`stop_and_go`: drive a leg, stop, turn on the spot, drive the next leg ... (like the paper's robot).

World NED. With turn_deg 90 the legs make a square; 0 gives a straight line with stops. Phases per leg:
drive ``leg_m`` at ``speed_m_s`` (instant starts and stops: the worst case for a follower), stand
``stop_s``, then turn by ``turn_deg`` (+ right) and go on. cfg: start_x_m (2.3), start_y_m (0),
heading_deg (0), still_s (5), legs (8), leg_m (4), speed_m_s (1.0), stop_s (3), turn_deg (90),
tag_height_m (0.45).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim.targets.base import CfgReader, TargetBase, read_path_keys


class StopAndGoTarget(TargetBase):
    kind = "stop_and_go"

    def __init__(self, start_x_m=2.3, start_y_m=0.0, heading_rad=0.0, still_s=5.0, legs=8, leg_m=4.0,
                 speed_m_s=1.0, stop_s=3.0, turn_rad=math.pi / 2, tag_height_m=0.45) -> None:
        super().__init__(tag_height_m, heading_rad)
        self.speed = float(speed_m_s)
        # legs: (t_start of the drive, x0, y0, heading); each drive lasts leg_m / speed then stop_s still
        self.drive_s = leg_m / speed_m_s
        self.stop_s = stop_s
        self.still_s = still_s
        self.legs: list[tuple[float, float, float, float]] = []
        x, y, h, t = float(start_x_m), float(start_y_m), float(heading_rad), float(still_s)
        for _ in range(legs):
            self.legs.append((t, x, y, h))
            x += leg_m * math.cos(h)
            y += leg_m * math.sin(h)
            t += self.drive_s + stop_s
            h += turn_rad
        self.end = (x, y, h - turn_rad)
        self.turn_rad = turn_rad

    def _leg(self, t: float) -> int:
        if not self.legs or t < self.legs[0][0]:
            return -1
        i = int((t - self.still_s) // (self.drive_s + self.stop_s))
        return min(i, len(self.legs) - 1)

    def planar(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        i = self._leg(t)
        if i < 0:
            return np.array(self.legs[0][1:3]) if self.legs else np.zeros(2), np.zeros(2)
        t0, x0, y0, h = self.legs[i]
        tau = min(t - t0, self.drive_s)
        moving = t - t0 < self.drive_s
        d = self.speed * tau
        v = self.speed if moving else 0.0
        return np.array([x0 + d * math.cos(h), y0 + d * math.sin(h)]), np.array([v * math.cos(h), v * math.sin(h)])

    def heading(self, t: float, vxy: np.ndarray) -> float:
        i = self._leg(t)
        if i < 0:
            return self.start_heading_rad
        return self.legs[i][3]  # the leg's heading, while driving and while stopped at its end

    @classmethod
    def cfg_kwargs(cls, r: CfgReader, rng: np.random.Generator) -> dict[str, Any]:
        return dict(
            read_path_keys(r, still_s=5.0, speed_m_s=1.0, tag_height_m=0.45, accel=False),
            legs=r.int("legs", 8, min_value=1),
            leg_m=r.float("leg_m", 4.0, positive=True),
            stop_s=r.float("stop_s", 3.0, min_value=0.0),
            turn_rad=math.radians(r.float("turn_deg", 90.0)),
        )
