"""`legs`: a scripted walk of straight legs, each with its own heading, length, speed and stop (adversarial tests).

World NED (x north, y east), heading 0 north, + clockwise. The target stands ``still_s`` at (start_x_m,
start_y_m), then walks each leg ``[heading_deg, distance_m, speed_m_s, stop_s]`` in turn: an instant start
at the leg's speed along its absolute heading, an instant stop (stops dead) after ``distance_m``, then
``stop_s`` still; turns are instant. A drone following from behind sits on the line from the target back
toward its start, so a leg with heading 180 deg after a leg of heading 0 is a charge straight at the drone
(a reversal after a stop), 150 / 210 deg a charge 30 deg off the line of sight. cfg: start_x_m (2.3),
start_y_m (0), still_s (20), legs (a list of [heading_deg, distance_m, speed_m_s, stop_s]; default: one
head-on charge of 3 m at 1 m/s), heading_deg (the heading while standing still before the first leg: 0),
tag_height_m (0.45).
"""

from __future__ import annotations

import bisect
import math
from typing import Any

import numpy as np

from sim.targets.base import CfgReader, TargetBase, read_path_keys

DEFAULT_LEGS = [[180.0, 3.0, 1.0, 3.0]]


class LegsTarget(TargetBase):
    kind = "legs"

    def __init__(self, start_x_m: float = 2.3, start_y_m: float = 0.0, still_s: float = 20.0,
                 legs: list[tuple[float, float, float, float]] | None = None, heading_rad: float = 0.0,
                 tag_height_m: float = 0.45) -> None:
        super().__init__(tag_height_m, heading_rad)
        legs = [tuple(map(float, leg)) for leg in (legs if legs is not None else DEFAULT_LEGS)]
        # per leg: (t_start, x0, y0, heading rad, drive_s, speed)
        self._legs: list[tuple[float, float, float, float, float, float]] = []
        x, y, t = float(start_x_m), float(start_y_m), float(still_s)
        for heading_deg, dist, speed, stop in legs:
            h = math.radians(heading_deg)
            drive = dist / speed
            self._legs.append((t, x, y, h, drive, speed))
            x += dist * math.cos(h)
            y += dist * math.sin(h)
            t += drive + stop
        self._starts = [leg[0] for leg in self._legs]
        self.start = (float(start_x_m), float(start_y_m))
        self.end_s = t

    def _leg(self, t: float) -> int:
        return bisect.bisect_right(self._starts, t) - 1

    def planar(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        i = self._leg(t)
        if i < 0:
            return np.array(self.start), np.zeros(2)
        t0, x0, y0, h, drive, speed = self._legs[i]
        tau = min(t - t0, drive)
        v = speed if t - t0 < drive else 0.0
        c, s = math.cos(h), math.sin(h)
        return np.array([x0 + speed * tau * c, y0 + speed * tau * s]), np.array([v * c, v * s])

    def heading(self, t: float, vxy: np.ndarray) -> float:
        i = self._leg(t)
        return self.start_heading_rad if i < 0 else self._legs[i][3]  # the leg's heading, driving and stopped

    @classmethod
    def cfg_kwargs(cls, r: CfgReader, rng: np.random.Generator) -> dict[str, Any]:
        r.used.add("legs")
        raw = r.cfg.get("legs", DEFAULT_LEGS)
        if not isinstance(raw, list) or not raw:
            raise ValueError("target.legs: expected a non-empty list of [heading_deg, distance_m, speed_m_s, stop_s]")
        legs = []
        for i, leg in enumerate(raw):
            if (not isinstance(leg, list) or len(leg) != 4
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in leg)):
                raise ValueError(f"target.legs[{i}]: expected [heading_deg, distance_m, speed_m_s, stop_s] numbers, got {leg!r}")
            _h, dist, speed, stop = (float(v) for v in leg)
            if dist <= 0 or speed <= 0 or stop < 0:
                raise ValueError(f"target.legs[{i}]: distance_m and speed_m_s must be > 0 and stop_s >= 0, got {leg!r}")
            legs.append(tuple(float(v) for v in leg))
        return dict(read_path_keys(r, still_s=20.0, tag_height_m=0.45, accel=False), legs=legs)
