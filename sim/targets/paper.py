"""The paper's simulated target (Sec. VII.A): still, a straight walk, then a serpentine of half-circles.

World NED, origin at the drone's take-off point. Defaults reproduce the paper: the target starts 2.3 m
ahead of the drone along +x, stands still 28 s, walks at 5 km/h (1.389 m/s) 30 m straight along +x, turns
sharply to +y (a 90 deg turn) and walks four alternating half-circles of radius 5 m, each moving it 10 m
back along -x: a serpentine of +-5 m amplitude in y and 20 m period (about 62.8 m, 45 s), then stops.
``mirror_y = true`` makes the first turn go to -y instead. tag_height_m defaults to 0.0, as the
follower's paper-sim preset assumes (the paper's simulated sensor gave the planar range directly).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim.targets.base import CfgReader, TargetBase, read_path_keys
from sim.targets.path import Path, PathTarget, SpeedProfile


class PaperTarget(PathTarget, TargetBase):
    kind = "paper"

    def __init__(
        self,
        start_x_m: float = 2.3,
        start_y_m: float = 0.0,
        still_s: float = 28.0,
        speed_m_s: float = 5.0 / 3.6,
        straight_m: float = 30.0,
        radius_m: float = 5.0,
        half_circles: int = 4,
        mirror_y: bool = False,
        accel_m_s2: float = 0.0,
        tag_height_m: float = 0.0,
    ) -> None:
        super().__init__(tag_height_m, start_heading_rad=0.0)
        side = -1.0 if mirror_y else 1.0
        path = Path(start_x_m, start_y_m, 0.0).line(straight_m)
        if half_circles > 0:
            path.turn(side * math.pi / 2)  # heading +y (east): the sharp 90 deg turn
            for i in range(half_circles):
                # first half-circle turns right (east -> south -> west), the next left, and so on
                path.arc(radius_m, side * (math.pi if i % 2 == 0 else -math.pi))
        self.path = path
        self.profile = SpeedProfile(path.length_m, still_s, speed_m_s, accel_m_s2)

    @classmethod
    def cfg_kwargs(cls, r: CfgReader, rng: np.random.Generator) -> dict[str, Any]:
        return dict(
            read_path_keys(r, still_s=28.0, speed_m_s=5.0 / 3.6, tag_height_m=0.0, heading=False),
            straight_m=r.float("straight_m", 30.0, min_value=0.0),
            radius_m=r.float("radius_m", 5.0, positive=True),
            half_circles=r.int("half_circles", 4),
            mirror_y=r.bool("mirror_y", False),
        )
