"""Target trajectories for the simulated world (one module per kind) and ``build_target``.

``build_target(cfg, rng)`` takes the scenario's ``[target]`` table (``kind`` plus the kind's parameters,
units in the names) and returns a ``Target`` whose ``pose(t)`` gives position NED (m; z = -tag height),
velocity NED (m/s) and the tag's heading (rad, 0 north, + clockwise). A bad cfg raises ValueError naming
the key (``target.<key>``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.registry import Registry
from sim.targets.base import Target, TargetBase

# kind -> "module:class"; imported when used. Every class has ``from_cfg(cfg, rng)`` (TargetBase's: the
# constructor on the kind's ``cfg_kwargs``) and answers the Target protocol.
KINDS = Registry(
    "target.kind",
    {
        "paper": "sim.targets.paper:PaperTarget",
        "flight": "sim.targets.flight:FlightTarget",
        "circle": "sim.targets.circle:CircleTarget",
        "figure8": "sim.targets.figure8:Figure8Target",
        "stop_and_go": "sim.targets.stop_and_go:StopAndGoTarget",
        "random_walk": "sim.targets.random_walk:RandomWalkTarget",
        "legs": "sim.targets.legs:LegsTarget",
    },
)


def build_target(cfg: dict[str, Any], rng: np.random.Generator | None = None) -> Target:
    """The target described by ``cfg`` (``kind`` defaults to "paper"); ``rng`` seeds random kinds."""
    cfg = dict(cfg or {})
    cls = KINDS.load(cfg.get("kind", "paper"))
    return cls.from_cfg(cfg, rng if rng is not None else np.random.default_rng(0))


__all__ = ["KINDS", "Target", "TargetBase", "build_target"]
