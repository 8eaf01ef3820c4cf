"""`circle`: still, then laps of a circle entered tangentially at the start point (world NED).

cfg: start_x_m (2.3), start_y_m (0), heading_deg (0: the first motion is along +x / north), radius_m (3),
laps (2), speed_m_s (1.0), still_s (5), clockwise (true: turning right seen from above), accel_m_s2 (0),
tag_height_m (1.0).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim.targets.base import CfgReader, TargetBase, read_path_keys
from sim.targets.path import Path, PathTarget, SpeedProfile


class CircleTarget(PathTarget, TargetBase):
    kind = "circle"

    def __init__(self, start_x_m=2.3, start_y_m=0.0, heading_rad=0.0, radius_m=3.0, laps=2.0, speed_m_s=1.0,
                 still_s=5.0, clockwise=True, accel_m_s2=0.0, tag_height_m=1.0) -> None:
        super().__init__(tag_height_m, heading_rad)
        sign = 1.0 if clockwise else -1.0
        self.path = Path(start_x_m, start_y_m, heading_rad).arc(radius_m, sign * 2 * math.pi * laps)
        self.profile = SpeedProfile(self.path.length_m, still_s, speed_m_s, accel_m_s2)
        self.center = np.array([start_x_m, start_y_m]) + sign * radius_m * np.array([-math.sin(heading_rad), math.cos(heading_rad)])

    @classmethod
    def cfg_kwargs(cls, r: CfgReader, rng: np.random.Generator) -> dict[str, Any]:
        return dict(
            read_path_keys(r, still_s=5.0, speed_m_s=1.0, tag_height_m=1.0),
            radius_m=r.float("radius_m", 3.0, positive=True),
            laps=r.float("laps", 2.0, positive=True),
            clockwise=r.bool("clockwise", True),
        )
