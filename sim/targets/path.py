"""Planar paths made of straight lines, arcs and sharp turns, walked with a speed profile (pure geometry).

Frame: world NED, planar part (x north, y east); heading 0 north, + clockwise, so a positive turn is to
the right. A path is parametrised by arc length s (m); ``SpeedProfile`` maps time (s) to s.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class _Seg:
    s0: float  # arc length at the segment's start, m
    length: float  # m
    x0: float
    y0: float
    h0: float  # heading at the start, rad
    k: float  # signed curvature, 1/m (+: turning right / clockwise); 0: straight


class Path:
    """A chain of segments from a start point and heading. Build with ``line``, ``arc`` and ``turn``."""

    def __init__(self, x0_m: float, y0_m: float, heading0_rad: float) -> None:
        self._segs: list[_Seg] = []
        self._starts: list[float] = []  # each segment's s0, for bisect
        self._hint = 0  # the segment found last (walks read nearby arc lengths in turn)
        self._x, self._y, self._h = float(x0_m), float(y0_m), float(heading0_rad)
        self.start = (float(x0_m), float(y0_m))
        self.length_m = 0.0

    def turn(self, dheading_rad: float) -> "Path":
        """A sharp turn on the spot (zero length), + clockwise."""
        self._h += dheading_rad
        return self

    def line(self, length_m: float) -> "Path":
        self._add(length_m, 0.0)
        return self

    def arc(self, radius_m: float, dheading_rad: float) -> "Path":
        """An arc of ``radius_m`` turning by ``dheading_rad`` (+ right / clockwise)."""
        if radius_m <= 0:
            raise ValueError("arc radius must be > 0")
        length = abs(dheading_rad) * radius_m
        self._add(length, math.copysign(1.0 / radius_m, dheading_rad))
        return self

    def _add(self, length: float, k: float) -> None:
        if length <= 0:
            return
        seg = _Seg(self.length_m, float(length), self._x, self._y, self._h, k)
        self._segs.append(seg)
        self._starts.append(seg.s0)
        (self._x, self._y), self._h = self._at(seg, length)
        self.length_m += length

    @staticmethod
    def _at(seg: _Seg, u: float) -> tuple[tuple[float, float], float]:
        h = seg.h0 + seg.k * u
        if seg.k == 0.0:
            return (seg.x0 + u * math.cos(seg.h0), seg.y0 + u * math.sin(seg.h0)), h
        return (seg.x0 + (math.sin(h) - math.sin(seg.h0)) / seg.k, seg.y0 - (math.cos(h) - math.cos(seg.h0)) / seg.k), h

    @property
    def end_heading_rad(self) -> float:
        return self._h

    def at_xyh(self, s_m: float) -> tuple[float, float, float]:
        """(x m, y m, heading rad) at arc length ``s_m`` (clamped to the path)."""
        if not self._segs:
            return self.start[0], self.start[1], self._h
        s = min(max(s_m, 0.0), self.length_m)
        segs, starts, k = self._segs, self._starts, self._hint
        if not (starts[k] <= s and (k + 1 == len(starts) or s < starts[k + 1])):
            # not on the last segment found: the last segment starting at or before s
            k = min(max(bisect.bisect_right(starts, s) - 1, 0), len(segs) - 1)
            self._hint = k
        seg = segs[k]
        (x, y), h = self._at(seg, min(s - seg.s0, seg.length))
        return x, y, h

    def at(self, s_m: float) -> tuple[np.ndarray, float]:
        """(position (x, y) m, heading rad) at arc length ``s_m`` (clamped to the path)."""
        x, y, h = self.at_xyh(s_m)
        return np.array([x, y]), h


class SpeedProfile:
    """Still for ``still_s``, then ``speed_m_s`` until ``length_m`` is walked, then still again.

    ``accel_m_s2`` > 0 ramps the speed up and down at that acceleration; 0 (default) steps it, like the
    paper's Gazebo actor.
    """

    def __init__(self, length_m: float, still_s: float, speed_m_s: float, accel_m_s2: float = 0.0) -> None:
        if speed_m_s <= 0:
            raise ValueError("speed must be > 0")
        self.length_m = float(length_m)
        self.still_s = float(still_s)
        self.v = float(speed_m_s)
        self.a = float(accel_m_s2)
        if self.a > 0:
            ramp_len = self.v * self.v / (2 * self.a)
            if 2 * ramp_len > self.length_m:  # never reaches full speed: a triangle profile
                self.v = math.sqrt(self.a * self.length_m)
                ramp_len = self.length_m / 2
            self.t_ramp = self.v / self.a
            self.ramp_len = ramp_len
        else:
            self.t_ramp = 0.0
            self.ramp_len = 0.0
        cruise = self.length_m - 2 * self.ramp_len
        self.t_cruise = cruise / self.v
        self.duration_s = 2 * self.t_ramp + self.t_cruise  # moving time
        self.end_s = self.still_s + self.duration_s

    def s_and_speed(self, t: float) -> tuple[float, float]:
        """(arc length m, speed m/s) at time ``t``."""
        tau = t - self.still_s
        if tau <= 0:
            return 0.0, 0.0
        if tau >= self.duration_s:
            return self.length_m, 0.0
        if tau < self.t_ramp:
            return 0.5 * self.a * tau * tau, self.a * tau
        tau2 = tau - self.t_ramp
        if tau2 < self.t_cruise:
            return self.ramp_len + self.v * tau2, self.v
        tau3 = tau2 - self.t_cruise
        return self.ramp_len + self.v * self.t_cruise + self.v * tau3 - 0.5 * self.a * tau3 * tau3, self.v - self.a * tau3


class PathTarget:
    """Mixin for TargetBase kinds that walk a ``Path`` with a ``SpeedProfile`` (set ``self.path``, ``self.profile``)."""

    path: Path
    profile: SpeedProfile

    def planar(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        s, v = self.profile.s_and_speed(t)
        x, y, h = self.path.at_xyh(s)
        return np.array([x, y]), np.array([v * math.cos(h), v * math.sin(h)])

    def heading(self, t: float, vxy: np.ndarray) -> float:
        s, _ = self.profile.s_and_speed(t)
        return self.path.at_xyh(s)[2]  # the path's tangent, also while still (at the start and the end)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        """As TargetBase.pose, computed in one pass."""
        pos, vel, yaw = self.pose_floats(t)
        return np.array(pos), np.array(vel), yaw

    def pose_floats(self, t: float) -> tuple[tuple[float, float, float], tuple[float, float, float], float]:
        """``pose`` in plain floats (the evaluation's hot path): NED position (m), velocity (m/s), yaw (rad)."""
        s, v = self.profile.s_and_speed(float(t))
        x, y, h = self.path.at_xyh(s)
        c, sn = math.cos(h), math.sin(h)
        yaw = math.atan2(sn, c)  # wrapped into (-pi, pi]
        return (float(x), float(y), -self.tag_height_m), (float(v * c), float(v * sn), 0.0), yaw
