"""`random_walk`: a seeded, smooth random walk inside a disc (world NED), deterministic per rng.

Turn rate and speed are Ornstein-Uhlenbeck processes (correlation time ``tau_s``); near the edge of the
disc of ``bound_radius_m`` around the start the walker steers back in. The path is drawn once at
construction on a ``dt_s`` grid for ``duration_s`` and interpolated smoothly; after that it stands still.
cfg: start_x_m (2.3), start_y_m (0), heading_deg (0), still_s (5), duration_s (600), dt_s (0.1),
speed_mean_m_s (0.8), speed_sigma_m_s (0.3), speed_max_m_s (1.5), turn_sigma_deg_s (30), tau_s (3),
bound_radius_m (10), tag_height_m (1.0).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from services.geometry import wrap_pi
from sim.targets.base import CfgReader, read_path_keys
from sim.targets.sampled import SampledTarget


def draw_walk(rng: np.random.Generator, start_xy, heading_rad: float, still_s: float, duration_s: float, dt_s: float,
              speed_mean: float, speed_sigma: float, speed_max: float, turn_sigma: float, tau_s: float,
              bound_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(times s, positions (N, 2) m) of one walk."""
    n = int(math.ceil(duration_s / dt_s)) + 1
    xy = np.empty((n + 1, 2))
    xy[0] = start_xy
    x, y = float(start_xy[0]), float(start_xy[1])
    h, w, v = heading_rad, 0.0, speed_mean
    a = math.exp(-dt_s / tau_s)
    b = math.sqrt(1.0 - a * a)
    normals = rng.standard_normal((n, 2))
    for i in range(n):
        w = a * w + b * turn_sigma * normals[i, 0]
        v = speed_mean + a * (v - speed_mean) + b * speed_sigma * normals[i, 1]
        v = min(max(v, 0.0), speed_max)
        dx, dy = x - start_xy[0], y - start_xy[1]
        dist = math.hypot(dx, dy)
        if dist > 0.8 * bound_radius_m:  # steer back towards the start, harder the further out
            back = math.atan2(-dy, -dx)
            gain = min(1.0, (dist - 0.8 * bound_radius_m) / (0.2 * bound_radius_m))
            w += gain * wrap_pi(back - h) / tau_s
        h += w * dt_s
        x += v * math.cos(h) * dt_s
        y += v * math.sin(h) * dt_s
        xy[i + 1] = (x, y)
    t = still_s + dt_s * np.arange(n + 1)
    return np.concatenate([[0.0], t]) if still_s > 0 else t, np.vstack([xy[:1], xy]) if still_s > 0 else xy


class RandomWalkTarget(SampledTarget):
    kind = "random_walk"

    @classmethod
    def from_cfg(cls, cfg: dict[str, Any], rng: np.random.Generator) -> "RandomWalkTarget":
        r = CfgReader(cls.kind, cfg)
        common = read_path_keys(r, still_s=5.0, tag_height_m=1.0, accel=False)
        start = (common["start_x_m"], common["start_y_m"])
        heading, still, tag_h = common["heading_rad"], common["still_s"], common["tag_height_m"]
        duration = r.float("duration_s", 600.0, positive=True)
        dt = r.float("dt_s", 0.1, positive=True)
        args = dict(
            speed_mean=r.float("speed_mean_m_s", 0.8, min_value=0.0),
            speed_sigma=r.float("speed_sigma_m_s", 0.3, min_value=0.0),
            speed_max=r.float("speed_max_m_s", 1.5, positive=True),
            turn_sigma=math.radians(r.float("turn_sigma_deg_s", 30.0, min_value=0.0)),
            tau_s=r.float("tau_s", 3.0, positive=True),
            bound_radius_m=r.float("bound_radius_m", 10.0, positive=True),
        )
        r.check_unknown()
        t, xy = draw_walk(rng, start, heading, still, duration, dt, **args)
        obj = cls(t, xy, tag_h)
        obj.start_heading_rad = heading
        obj.head[0] = heading
        return obj
