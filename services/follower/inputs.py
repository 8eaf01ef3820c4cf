"""Checks of incoming samples (absurd / non-finite values are rejected, never fatal) and the UWB mounting."""

from __future__ import annotations

import math

from schemas.uwb import UwbMeasurement
from schemas.vehicle import VehicleState
from services.follower.config import FollowerConfig
from services.follower.controllers.base import MountedMeasurement
from services.geometry import wrap_pi


def _finite(*values: float | None) -> bool:
    """Every value is None or a finite int / float (a plain loop: this runs on every sample)."""
    isfinite = math.isfinite
    for v in values:
        if type(v) is float:  # the usual case, without the isinstance checks
            if not isfinite(v):
                return False
        elif v is not None and not (isinstance(v, (int, float)) and isfinite(v)):
            return False
    return True


def mount_aoa_rad(aoa_antenna_rad: float, aoa_sign: int, antenna_yaw_offset_rad: float) -> float:
    """AoA in the antenna frame -> bearing in the body frame FRD, rad, + clockwise, wrapped to (-pi, pi]."""
    return wrap_pi(aoa_sign * aoa_antenna_rad + antenna_yaw_offset_rad)


def uwb_problem(msg: UwbMeasurement, config: FollowerConfig, now: float) -> str | None:
    """Why a UWB sample is rejected (absurd, non-finite, wrong tag, from the future), or None if acceptable."""
    if not _finite(msg.stamp, msg.range_m, msg.aoa_rad):
        return "non-finite value"
    if config.tag is not None and msg.tag != config.tag:
        return f"tag {msg.tag!r} is not the followed tag {config.tag!r}"
    if msg.range_m is not None and not 0.0 <= msg.range_m <= config.max_range_m:
        return f"range {msg.range_m!r} m outside [0, {config.max_range_m:g}] m"
    if msg.aoa_rad is not None and abs(msg.aoa_rad) > math.pi:
        return f"|aoa| {abs(msg.aoa_rad):.3f} rad > pi"
    if msg.stamp > now + config.max_future_s:
        return f"stamp {msg.stamp:.3f} s is {msg.stamp - now:.3f} s in the future"
    return None


def mounted(msg: UwbMeasurement, config: FollowerConfig) -> MountedMeasurement | None:
    """The measurement the law sees, or None for a block without a range (error status, no range)."""
    if msg.status != "ok" or msg.range_m is None:
        return None
    aoa = msg.aoa_rad
    if aoa is not None and msg.fom is not None and msg.fom == 0:
        aoa = None  # figure of merit 0: the firmware says the angle is invalid
    if aoa is not None:
        aoa = mount_aoa_rad(aoa, config.aoa_sign, config.antenna_yaw_offset_rad)
    return MountedMeasurement(stamp=msg.stamp, block=msg.block, range_m=msg.range_m, aoa_rad=aoa, tag=msg.tag)


def vehicle_problem(msg: VehicleState, now: float, max_future_s: float) -> str | None:
    """Why a vehicle state is rejected, or None."""
    if not _finite(msg.stamp, msg.x_m, msg.y_m, msg.z_m, msg.vx_m_s, msg.vy_m_s, msg.vz_m_s, msg.yaw_rad, msg.battery_remaining_frac):
        return "non-finite value"
    if abs(msg.yaw_rad) > math.pi + 1e-6:
        return f"|yaw| {abs(msg.yaw_rad):.3f} rad > pi"
    if abs(msg.x_m) > 1e5 or abs(msg.y_m) > 1e5 or abs(msg.z_m) > 1e5:
        return "position beyond 100 km of the origin"
    if msg.stamp > now + max_future_s:
        return f"stamp {msg.stamp:.3f} s is {msg.stamp - now:.3f} s in the future"
    return None


class StampSync:
    """Reads one input stream's stamps on the consumer's clock, and adopts a clock-base jump of the source.

    ``judge(stamp, now)`` -> (stamp on the consumer's base, None), or (None, why) for a sample refused as "in
    the future". The stamp is read as ``stamp - offset_s`` (offset 0 until a jump is adopted). The rule:

    - a sample more than ``ahead_s`` in the future is refused, but when the refused samples of at least
      ``settle_s`` of their own stamps (and ``min_samples`` of them, none in time between) all show the same
      offset to ``now`` (within ``tolerance_s``), the source's time base jumped (a reconnection, a host's clock
      step): that offset (the largest seen, so the freshest of them reads as age 0) is adopted. A lagging
      clock of ours (a sim clock that has not caught up yet) does not qualify: while our ``now`` stands still
      and the stamps advance, the offsets grow;
    - a sample more than ``behind_s`` old while an offset is adopted counts the same way toward a smaller
      offset, never below 0: an adopted jump can be undone, but a stamp is never read as fresher than its raw
      value says (late data stays late: latency must not be "resynchronised" away).
    """

    def __init__(self, ahead_s: float, behind_s: float, settle_s: float = 1.0, tolerance_s: float = 0.2, min_samples: int = 5) -> None:
        self.ahead_s, self.behind_s = ahead_s, behind_s
        self.settle_s, self.tolerance_s, self.min_samples = settle_s, tolerance_s, min_samples
        self.offset_s = 0.0
        self.resyncs = 0
        self._cand: list[tuple[float, float]] = []  # (raw stamp, raw stamp - now) of the out-of-time samples

    def judge(self, stamp: float, now: float) -> tuple[float | None, str | None]:
        s = stamp - self.offset_s
        ahead = s - now > self.ahead_s
        late = self.offset_s > 0.0 and now - s > self.behind_s
        if not ahead and not late:
            self._cand = []
            return s, None
        o = stamp - now
        c = self._cand
        if c and (abs(o - c[0][1]) > self.tolerance_s or stamp <= c[-1][0]):
            c.clear()
        c.append((stamp, o))
        if len(c) >= self.min_samples and c[-1][0] - c[0][0] >= self.settle_s:
            self.offset_s = max(0.0, max(e[1] for e in c))
            self.resyncs += 1
            self._cand = []
            return stamp - self.offset_s, None
        if ahead:
            return None, f"stamp {stamp:.3f} s is {s - now:.3f} s in the future"
        return s, None  # late: accepted (as stale), counting toward undoing the offset
