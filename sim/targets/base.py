"""The target template: every target kind answers ``pose(t)`` with position, velocity (world NED) and heading.

A kind implements ``planar(t) -> (xy_m, vxy_m_s)`` (north, east); the base adds the tag height (z = -h_t,
NED down) and the heading (yaw, 0 north, + clockwise) taken from the planar velocity and held while the
target stands still. Pure: no clock, no I/O; ``t`` is seconds since the scenario's start.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import numpy as np

from services.geometry import wrap_pi

# below this planar speed (m/s) the target is "still" and keeps its previous heading
STILL_SPEED_M_S = 1e-3


@runtime_checkable
class Target(Protocol):
    """What the world asks a target."""

    kind: str
    tag_height_m: float

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(position NED m (3,), velocity NED m/s (3,), heading yaw rad) at time ``t`` s."""
        ...


class CfgReader:
    """Reads a target's cfg table: typed, with defaults, naming the key on a bad value."""

    def __init__(self, kind: str, cfg: dict[str, Any], table: str = "target", kind_key: str = "kind") -> None:
        self.kind = kind
        self.table = table
        self.cfg = dict(cfg)
        self.used: set[str] = {kind_key}

    def float(self, key: str, default: float, *, min_value: float | None = None, positive: bool = False) -> float:
        self.used.add(key)
        raw = self.cfg.get(key, default)
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise ValueError(f"{self.table}.{key}: expected a number, got {raw!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"{self.table}.{key}: must be finite, got {raw!r}")
        if positive and value <= 0:
            raise ValueError(f"{self.table}.{key}: must be > 0, got {value}")
        if min_value is not None and value < min_value:
            raise ValueError(f"{self.table}.{key}: must be >= {min_value}, got {value}")
        return value

    def int(self, key: str, default: int, *, min_value: int = 0) -> int:
        self.used.add(key)
        raw = self.cfg.get(key, default)
        if isinstance(raw, bool) or not isinstance(raw, (int, float)) or int(raw) != raw:
            raise ValueError(f"{self.table}.{key}: expected an integer, got {raw!r}")
        if int(raw) < min_value:
            raise ValueError(f"{self.table}.{key}: must be >= {min_value}, got {raw}")
        return int(raw)

    def bool(self, key: str, default: bool) -> bool:
        self.used.add(key)
        raw = self.cfg.get(key, default)
        if not isinstance(raw, bool):
            raise ValueError(f"{self.table}.{key}: expected true or false, got {raw!r}")
        return raw

    def str(self, key: str, default: str | None, choices: tuple[str, ...] | None = None) -> str | None:
        self.used.add(key)
        raw = self.cfg.get(key, default)
        if raw is not None and not isinstance(raw, str):
            raise ValueError(f"{self.table}.{key}: expected a string, got {raw!r}")
        if choices is not None and raw not in choices:
            raise ValueError(f"{self.table}.{key}: expected one of {', '.join(choices)}, got {raw!r}")
        return raw

    def rate(self, key: str, default: float) -> float:
        """A probability in [0, 1]."""
        value = self.float(key, default, min_value=0.0)
        if value > 1.0:
            raise ValueError(f"{self.table}.{key}: must be <= 1, got {value}")
        return value

    def check_unknown(self) -> None:
        unknown = sorted(set(self.cfg) - self.used)
        if unknown:
            raise ValueError(f"{self.table}: unknown key(s) for {self.kind!r}: {', '.join(unknown)}")


def read_path_keys(r: CfgReader, *, still_s: float, tag_height_m: float, speed_m_s: float | None = None,
                   heading: bool = True, accel: bool = True) -> dict[str, Any]:
    """The cfg keys the path kinds share, as constructor keywords: start_x_m (2.3), start_y_m (0),
    heading_deg (0, as heading_rad; ``heading``), still_s, speed_m_s (when a default is given), accel_m_s2
    (0; ``accel``), tag_height_m; the defaults not given here are the kind's."""
    kw: dict[str, Any] = {"start_x_m": r.float("start_x_m", 2.3), "start_y_m": r.float("start_y_m", 0.0)}
    if heading:
        kw["heading_rad"] = math.radians(r.float("heading_deg", 0.0))
    kw["still_s"] = r.float("still_s", still_s, min_value=0.0)
    if speed_m_s is not None:
        kw["speed_m_s"] = r.float("speed_m_s", speed_m_s, positive=True)
    if accel:
        kw["accel_m_s2"] = r.float("accel_m_s2", 0.0, min_value=0.0)
    kw["tag_height_m"] = r.float("tag_height_m", tag_height_m, min_value=0.0)
    return kw


class TargetBase:
    """Template: subclasses set ``kind`` and implement ``planar``; the base turns it into a full pose.

    Built by ``from_cfg(cfg, rng)`` (the registry's convention, sim/targets/__init__.py): by default the
    constructor called with ``cfg_kwargs(r, rng)``, every key checked; kinds that need more override it."""

    kind = "base"
    # common cfg: tag_height_m (tag above the ground, m), start_heading_rad (heading before the first motion)
    DEFAULT_TAG_HEIGHT_M = 1.0

    def __init__(self, tag_height_m: float, start_heading_rad: float = 0.0) -> None:
        if tag_height_m < 0:
            raise ValueError(f"target.tag_height_m: must be >= 0, got {tag_height_m}")
        self.tag_height_m = float(tag_height_m)
        self.start_heading_rad = float(start_heading_rad)

    @classmethod
    def from_cfg(cls, cfg: dict[str, Any], rng: np.random.Generator) -> "TargetBase":
        """The target of the scenario's [target] table ``cfg``; ValueError naming a bad or unknown key."""
        r = CfgReader(cls.kind, cfg)
        obj = cls(**cls.cfg_kwargs(r, rng))
        r.check_unknown()
        return obj

    @classmethod
    def cfg_kwargs(cls, r: CfgReader, rng: np.random.Generator) -> dict[str, Any]:
        """The constructor's keywords read from the cfg (the kind's keys and their defaults)."""
        raise NotImplementedError

    def planar(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """((north, east) m, (v_north, v_east) m/s) at ``t``."""
        raise NotImplementedError

    def heading(self, t: float, vxy: np.ndarray) -> float:
        """Heading (rad, 0 north, + clockwise): along the velocity; while still, the last moving heading."""
        if math.hypot(vxy[0], vxy[1]) > STILL_SPEED_M_S:
            return math.atan2(vxy[1], vxy[0])
        return self.still_heading(t)

    def still_heading(self, t: float) -> float:
        """Heading while standing still at ``t``; kinds that stop mid-way override it."""
        return self.start_heading_rad

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        xy, vxy = self.planar(float(t))
        pos = np.array([xy[0], xy[1], -self.tag_height_m], dtype=float)
        vel = np.array([vxy[0], vxy[1], 0.0], dtype=float)
        return pos, vel, wrap_pi(self.heading(float(t), vxy))

    def pose_floats(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float], float]:
        """``pose`` in plain floats: NED position (m), velocity (m/s), yaw (rad). Kinds may compute it directly."""
        pos, vel, yaw = self.pose(t)
        return tuple(pos.tolist()), tuple(vel.tolist()), float(yaw)

