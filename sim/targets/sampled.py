"""Targets defined by samples: positions at known times, interpolated smoothly (cubic Hermite), with the
heading held while the target stands still. Pure numpy. Planar frame: world NED (x north, y east).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from sim.targets.base import TargetBase


def hermite_tangents(t: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Monotone-limited (PCHIP-like) tangents dp/dt of samples ``p`` (N, k) at strictly rising times ``t``.

    The limiter keeps a still stretch still (no overshoot between equal samples).
    """
    h = np.diff(t)[:, None]
    delta = np.diff(p, axis=0) / h
    m = np.zeros_like(p)
    if len(t) < 2:
        return m
    m[0], m[-1] = delta[0], delta[-1]
    d0, d1 = delta[:-1], delta[1:]
    h0, h1 = h[:-1], h[1:]
    same_sign = (d0 * d1) > 0
    w1, w2 = 2 * h1 + h0, h1 + 2 * h0
    with np.errstate(divide="ignore", invalid="ignore"):
        harm = (w1 + w2) / (w1 / d0 + w2 / d1)
    m[1:-1] = np.where(same_sign, harm, 0.0)
    return m


class SampledTarget(TargetBase):
    """Interpolates samples (times s, positions (N, 2) m); before the first / after the last it stands still."""

    kind = "sampled"

    def __init__(self, t_s: np.ndarray, xy_m: np.ndarray, tag_height_m: float, still_speed_m_s: float = 0.03) -> None:
        t_s = np.asarray(t_s, dtype=float)
        xy_m = np.asarray(xy_m, dtype=float)
        if t_s.ndim != 1 or xy_m.shape != (len(t_s), 2) or len(t_s) < 2:
            raise ValueError("samples: need N >= 2 times and N x 2 positions")
        if np.any(np.diff(t_s) <= 0):
            raise ValueError("samples: times must rise strictly")
        super().__init__(tag_height_m)
        self.t = t_s
        self.xy = xy_m
        self.m = hermite_tangents(t_s, xy_m)
        # heading at each sample: along the motion, held from the last moving sample while still
        speed = np.linalg.norm(self.m, axis=1)
        head = np.empty(len(t_s))
        moving = speed > still_speed_m_s
        first = int(np.argmax(moving)) if moving.any() else 0
        current = math.atan2(self.m[first, 1], self.m[first, 0]) if moving.any() else 0.0
        for i in range(len(t_s)):
            if moving[i]:
                current = math.atan2(self.m[i, 1], self.m[i, 0])
            head[i] = current
        self.head = head
        # plain lists for the per-call lookups
        self._tl = [float(v) for v in t_s]
        self._xyl = [(float(a), float(b)) for a, b in xy_m]
        self._ml = [(float(a), float(b)) for a, b in self.m]
        self.start_heading_rad = float(head[0])
        self.still_speed_m_s = still_speed_m_s

    def planar(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        ts = self._tl
        if t <= ts[0]:
            return self.xy[0].copy(), np.zeros(2)
        if t >= ts[-1]:
            return self.xy[-1].copy(), np.zeros(2)
        i = bisect.bisect_right(ts, t) - 1
        h = ts[i + 1] - ts[i]
        u = (t - ts[i]) / h
        (x0, y0), (x1, y1) = self._xyl[i], self._xyl[i + 1]
        (mx0, my0), (mx1, my1) = self._ml[i], self._ml[i + 1]
        u2, u3 = u * u, u * u * u
        h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, (u3 - 2 * u2 + u) * h, -2 * u3 + 3 * u2, (u3 - u2) * h
        d00, d10, d01, d11 = (6 * u2 - 6 * u) / h, 3 * u2 - 4 * u + 1, (-6 * u2 + 6 * u) / h, 3 * u2 - 2 * u
        pos = np.array([h00 * x0 + h10 * mx0 + h01 * x1 + h11 * mx1, h00 * y0 + h10 * my0 + h01 * y1 + h11 * my1])
        vel = np.array([d00 * x0 + d10 * mx0 + d01 * x1 + d11 * mx1, d00 * y0 + d10 * my0 + d01 * y1 + d11 * my1])
        return pos, vel

    def heading(self, t: float, vxy: np.ndarray) -> float:
        if math.hypot(vxy[0], vxy[1]) > self.still_speed_m_s:
            return math.atan2(vxy[1], vxy[0])
        i = min(max(bisect.bisect_right(self._tl, t) - 1, 0), len(self._tl) - 1)
        return float(self.head[i])
