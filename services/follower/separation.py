"""The separation guard's view of the target under every law: the measured planar ranges, the tracker that gives
the target's velocity, and the guard (guard.py) applied to a law's command. Pure: samples and ``now`` in.

The guard acts on the MEASURED planar range (eq. 3 with the vehicle's height), carried to ``now`` by the closing
speed; the line of sight is the law's bearing, else the tracked target's; the target's velocity toward the drone
comes from the tracker after a few samples (before: the measured range rate). The tracker is the law's own (uwbf)
or one built with the same settings and fed here (paper law).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from schemas.vehicle import VehicleState
from services.follower.config import FollowerConfig
from services.follower.controllers.base import Controller, MountedMeasurement
from services.follower.guard import GuardInput, GuardOutput, SeparationGuard
from services.geometry import antenna_height_above_tag_m, planar_range_m

RATE_WINDOW_S = 0.25  # measured planar ranges within this of the latest (3 samples at 10 Hz) give the range rate
TRACKER_UPDATES = 3  # the tracker's target velocity is the closing estimate after this many samples
RESTART_S = 0.5  # a gap this long between law commands: following (re)started, the approach shaping re-arms
RESET_AFTER = 3  # the guard changed this many law commands in a row: the law is reset (anti-windup); 1 reset
# the paper law at paper-sim's turn (range RMS 0.25 -> 0.31 m), 5 let its integral push back in (seeds 1-5)
TRACKER_MIN_DT_S = 0.04  # the tracker fed here takes samples at most 25 Hz (UWB runs at 10 Hz)
_ACTING = ("brake", "retreat", "outrun")  # guard states that changed the law's command
_BACKING = ("retreat", "outrun")


def _guard_tracker(controller: Controller, config: FollowerConfig):
    """(the TargetTracker the guard reads, whether it is fed here): the law's own tracker (uwbf), else one
    built with the same settings as the uwbf law's (the tracker_* config fields)."""
    from services.follower.controllers import load_calibration
    from services.follower.tracker import TargetTracker, params_from_config

    t = getattr(controller, "tracker", None)
    if isinstance(t, TargetTracker):
        return t, False
    return TargetTracker(params_from_config(config), load_calibration(config.calibration_file)), True


@dataclass(frozen=True)
class GuardedCommand:
    """A law's horizontal velocity after the guard, m/s NED; ``reset_law``: reset the law's memory now
    (anti-windup); ``note``: a line for the log when the guard starts or stops backing away (else None)."""

    vx_m_s: float
    vy_m_s: float
    reset_law: bool = False
    note: str | None = None


class TargetSeparation:
    """The separation guard around the law's commands, and the measured ranges and the tracker it reads."""

    def __init__(self, config: FollowerConfig, controller: Controller) -> None:
        self.config = config
        self.guard = SeparationGuard(config.min_distance_m, config.following_distance_m, config.max_speed_m_s)
        self.tracker, self._own_tracker = _guard_tracker(controller, config)
        self._rho_hist: list[tuple[float, float]] = []  # (stamp s, measured planar range m) of recent samples
        self._rho_guard: tuple[float, float] | None = None  # (stamp, planar range m) with the height error assumed
        self._tracker_fed: float | None = None  # stamp of the last sample fed to the tracker here
        self._guard_t: float | None = None  # when the guard last saw a law command
        self._guard_out: GuardOutput | None = None  # its last output (None: no range / bearing then)
        self._acting = 0  # consecutive law commands the guard changed (brake, retreat, outrun)

    def record(self, m: MountedMeasurement, v: VehicleState | None) -> None:
        """A new valid sample: its measured planar range (eq. 3 with the vehicle's height), and the tracker fed
        (when it is not the law's own)."""
        c = self.config
        if v is None:
            return
        dh = antenna_height_above_tag_m(v.z_m, c.antenna_height_m, c.tag_height_m)
        rho = planar_range_m(m.range_m, dh)
        if rho is None:
            rho = 0.0  # no planar solution (the tag about straight below): for the bubble, as close as can be
        h = [p for p in self._rho_hist if m.stamp - p[0] <= RATE_WINDOW_S]
        h.append((m.stamp, rho))
        self._rho_hist = h
        sig = c.tracker_height_sigma_m or 0.0
        if sig > 0.0:  # the guard's planar range with a height-estimate error of 2 sigma the wrong way (GPS/baro walk)
            rho_low = planar_range_m(m.range_m, abs(dh) + 2.0 * sig)
            self._rho_guard = (m.stamp, 0.0 if rho_low is None else rho_low)
        if self._own_tracker and (self._tracker_fed is None or m.stamp - self._tracker_fed >= TRACKER_MIN_DT_S):
            # the guard's tracker runs whatever the law (the uwbf law feeds its own); a flood above 25 Hz is
            # decimated for it (an EKF update costs ~0.4 ms: a 5 kHz flood must not starve the loop)
            self._tracker_fed = m.stamp
            self.tracker.update(m.stamp, m.range_m, m.aoa_rad, (v.x_m, v.y_m, v.z_m), v.yaw_rad, v.roll_rad, v.pitch_rad)

    def measured_range(self, now: float) -> tuple[float, float] | None:
        """(planar range m, range rate m/s) from the latest valid UWB samples, the range carried to ``now``
        by the rate when it shrinks; None without a sample fresher than hover_after_s."""
        h = self._rho_hist
        if not h or now - h[-1][0] > self.config.hover_after_s:
            return None
        rate = 0.0
        if len(h) >= 3:
            # least squares slope; plain loops summing in order (as sum() does, without generator frames)
            st = sr = 0.0
            for ti, ri in h:
                st += ti
                sr += ri
            t0, r0 = st / len(h), sr / len(h)
            stt = str_ = 0.0
            for ti, ri in h:
                stt += (ti - t0) ** 2
                str_ += (ti - t0) * (ri - r0)
            if stt > 1e-6:
                rate = str_ / stt
        rho = h[-1][1] + min(rate, 0.0) * max(now - h[-1][0], 0.0)
        return max(rho, 0.0), rate

    def guard_input(self, bearing: float | None, v: VehicleState | None, now: float) -> GuardInput | None:
        """The guard's view at ``now``: the latest measured planar range carried forward by the closing speed,
        the line of sight (the law's bearing, else the tracked target's) and the target's velocity toward the
        drone from the tracker (after a few samples; before, the measured range rate); None without a fresh
        range or a direction."""
        h = self._rho_hist
        if not h or v is None or now - h[-1][0] > self.config.hover_after_s:
            return None
        stamp, rho = h[-1]
        if self._rho_guard is not None and self._rho_guard[0] == stamp:
            rho = self._rho_guard[1]
        tr = self.tracker
        est = tr.estimate(now) if tr.initialized and tr.updates_since_init >= TRACKER_UPDATES else None
        if bearing is not None:  # the law's own line of sight (measured bearing, or its tracked target)
            ex, ey = math.cos(bearing), math.sin(bearing)
        elif est is not None:
            dx, dy = float(est[0][0]) - v.x_m, float(est[0][1]) - v.y_m
            d = math.hypot(dx, dy)
            if not (d > 1e-3 and math.isfinite(d)):
                return None
            ex, ey = dx / d, dy / d
        else:
            return None
        w = None if est is None else -(float(est[1][0]) * ex + float(est[1][1]) * ey)
        u0 = v.vx_m_s * ex + v.vy_m_s * ey
        if w is None:
            meas = self.measured_range(now)
            w = 0.0 if meas is None else -(meas[1] + u0)
        closing = u0 + w
        rho = max(rho - max(closing, 0.0) * max(now - stamp, 0.0), 0.0)
        if not all(math.isfinite(x) for x in (rho, ex, ey, u0, w)):
            return None
        return GuardInput(range_m=rho, ex=ex, ey=ey, drone_toward_m_s=u0, target_toward_m_s=w)

    def command(self, vx: float, vy: float, bearing: float | None, v: VehicleState | None, now: float) -> GuardedCommand:
        """A law's horizontal velocity through the separation guard (guard.py)."""
        if self._guard_t is None or now - self._guard_t > RESTART_S:
            self.guard.reset()  # following (re)started: the approach shaping may engage again
        self._guard_t = now
        inp = self.guard_input(bearing, v, now)
        prev = self._guard_out.state if self._guard_out is not None else "clear"
        if inp is None:
            self._guard_out = None
            return GuardedCommand(vx, vy)
        out = self.guard.step(now, vx, vy, inp)
        self._guard_out = out
        self._acting = self._acting + 1 if out.state in _ACTING else 0
        # anti-windup: the law's memory (the paper law's integral) would keep pushing toward the target
        reset_law = self._acting >= RESET_AFTER
        note = None
        if (out.state in _BACKING) != (prev in _BACKING) or (out.state == "outrun") != (prev == "outrun"):
            what = {
                "retreat": "backing away",
                "outrun": "target closing faster than the drone can retreat at max_speed_m_s: full-speed retreat",
            }.get(out.state, f"{out.state} again")
            note = f"separation guard: {what} (range {inp.range_m:.2f} m, closing {out.closing_speed_m_s:.2f} m/s)"
        return GuardedCommand(out.vx_m_s, out.vy_m_s, reset_law, note)

    def status(self, now: float) -> dict[str, Any]:
        """The guard's FollowerStatus fields (guard, closing_speed_m_s, time_to_contact_s) from its last step
        within RESTART_S; {} without one."""
        g = self._guard_out
        if g is None or self._guard_t is None or now - self._guard_t > RESTART_S:
            return {}
        out: dict[str, Any] = {"guard": g.state}
        if math.isfinite(g.closing_speed_m_s) and abs(g.closing_speed_m_s) <= 1e9:
            out["closing_speed_m_s"] = float(g.closing_speed_m_s)
        if g.time_to_contact_s is not None and math.isfinite(g.time_to_contact_s) and abs(g.time_to_contact_s) <= 1e9:
            out["time_to_contact_s"] = min(float(g.time_to_contact_s), 1e6)
        return out
