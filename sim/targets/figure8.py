"""`figure8`: still, then a figure eight of two tangent circles (a right loop, then a left loop), world NED.

The crossing point is the start; the first motion is along ``heading_deg``. cfg: start_x_m (2.3),
start_y_m (0), heading_deg (0), radius_m (2.5), laps (2: each lap is both loops), speed_m_s (1.0),
still_s (5), accel_m_s2 (0), tag_height_m (1.0).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim.targets.base import CfgReader, TargetBase, read_path_keys
from sim.targets.path import Path, PathTarget, SpeedProfile


class Figure8Target(PathTarget, TargetBase):
    kind = "figure8"

    def __init__(self, start_x_m=2.3, start_y_m=0.0, heading_rad=0.0, radius_m=2.5, laps=2, speed_m_s=1.0,
                 still_s=5.0, accel_m_s2=0.0, tag_height_m=1.0) -> None:
        super().__init__(tag_height_m, heading_rad)
        path = Path(start_x_m, start_y_m, heading_rad)
        for _ in range(laps):
            path.arc(radius_m, 2 * math.pi).arc(radius_m, -2 * math.pi)
        self.path = path
        self.profile = SpeedProfile(path.length_m, still_s, speed_m_s, accel_m_s2)

    @classmethod
    def cfg_kwargs(cls, r: CfgReader, rng: np.random.Generator) -> dict[str, Any]:
        return dict(
            read_path_keys(r, still_s=5.0, speed_m_s=1.0, tag_height_m=1.0),
            radius_m=r.float("radius_m", 2.5, positive=True),
            laps=r.int("laps", 2, min_value=1),
        )
