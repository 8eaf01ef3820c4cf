"""The `uwbf` control law: the target tracker, a stand-off point behind the target, feed-forward + PID.

World = local NED, body FRD, rad, m, m/s. Pure (no I/O, no clock: ``now`` is an argument).

Each UWB sample updates the tracker (services.follower.tracker) with the vehicle's pose; each sample and each
10 Hz tick between samples then commands, from the tracker's prediction at ``now``:

* stand-off point  p_sp = p_t + lead_s v_t + D u,  u = unit vector from the target to the drone (line of sight;
                   lead_s: the target predicted ahead by the vehicle's lag, 0 by default),
                   blended toward "behind the target's velocity" as the target walks (full at 4 m/s), only
                   while the drone is already on the back half: a drone that drifted to the side of the
                   path (a GPS estimate jump) is pulled back behind, so a turn toward that side does not
                   walk the target into it (paper-sim-gps seed 105 came within 0.03 m without it);
* error            e = p_sp - p_drone, its radial part replaced by D - rho, rho the MEASURED planar range
                   (eq. 3) carried forward by the relative velocity: relative, so a jump of the drone's own
                   position estimate (GPS) does not look like a range error;
* velocity         v = v_ff + Kp e + Ki int(e) + Kd (v_ff - v_drone) + Kr int(e . u) u,
                   v_ff = ff_gain x the target's tracked velocity weighted by the tracker's confidence in it
                   (s^2 / (s^2 + var)); inside the following distance its component toward the target fades
                   out (none at min_distance_m). ff_gain > 1 and the radial integral Kr (``radial_ki``, clamped
                   to ``radial_integral_limit_m_s``, never reset: the line of sight does not turn with the
                   target's path) make up PX4's velocity deficit (the SIH-calibrated vehicle reaches ~70 % of a
                   commanded speed before its slow integral: shared/reference/px4-sih-response.md);
* a target that stops (issue 16, all off by default; uwbf-real sets close_kp, close_from_m): inside the following distance the
                   radial error gets an extra gain ``close_kp`` beyond ``close_from_m`` (with ``close_lead_s`` on the
                   range predicted that far ahead by the closing speed, the drone's velocity minus the tracked
                   target's: the dip to come is seen while the drone still flies on), the feed-forward toward the
                   target is gone ``ff_fade_m`` inside it, and the radial integral's pull toward the target is
                   dropped once the measured range is ``radial_release_m`` inside it (PX4 takes ~0.6 s to stop the
                   vehicle: whatever still pushes toward a stopped target deepens the dip);
* yaw              toward the target (bearing of the tracked target from the drone), 3 deg dead band;
* limits           |v| <= max_speed_m_s, |dv/dt| <= max_accel_m_s2 (5 m/s^2 by default, braking 3x harder), no approach inside
                   min_distance_m (the core applies its own limits on top).

Why the line of sight and not "behind the target's velocity": on the line of sight the stand-off point
moves continuously with the target, the drone never has to fly around the target at a turn or a reversal
(the paper's serpentine reverses every 10 m), and AoA stays near zero by construction (the paper's policy:
planar distance D at AoA 0). Behind-the-velocity points jump by up to 2 D when the target turns, and
the drone would cross the target's path. The feed-forward removes the lag a pure PID has on a moving
target, so the integral is only needed for small biases: it integrates only while the command is not
saturated and its contribution is clamped (anti-windup), and it is reset on a direction change of the
target larger than 90 deg (the paper's integral made the drone stop at turns).

Loss of measurements: between samples the tracker predicts (covariance grows) and the law keeps
following the prediction; the core hovers after ``hover_after_s`` and lands after ``land_after_s`` (the
uwbf presets give a longer predict phase: 1.5 s, then hover, land at 4 s).

Parameters: UwbfParams (the gains and distances from FollowerConfig; the law's own constants default there,
a FollowerConfig field of the same name overrides each). Tracker settings: services.follower.tracker
(FOLLOWER_PARAMS, the real device: array angle, PAVRG 10; then the FollowerConfig fields ``tracker_*``: the
simulation scenarios set planar / 1 to match their sensor); tag and antenna heights, and ``calibration_file``,
always come from the config. The tracker must match the sensor: a moving-average
sensor read as white makes the heading loop unstable (the lagged angle follows the drone's own yaw).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, fields

import numpy as np

from schemas.vehicle import VehicleState
from services.follower.config import FollowerConfig
from services.follower.controllers import law_params, load_calibration
from services.follower.controllers.base import ControlCommand, ControllerDiagnostics, MountedMeasurement
from services.follower.filters import LowPass, ReversalDetector, ScalarIntegrator, SlewLimiter, VectorIntegrator
from services.follower.tracker import TargetTracker, params_from_config
from services.geometry import antenna_height_above_tag_m, planar_range_m, wrap_pi

_LOS_MIN_M = 1e-3  # closer than this the line of sight has no direction (the heading's reverse is used)


@dataclass(frozen=True)
class UwbfParams:
    """The uwbf law's parameters; units in the names. The first group comes from FollowerConfig as it is; the
    law's own constants default here, and a FollowerConfig field of the same name, when set, overrides each."""

    following_distance_m: float  # stand-off distance D from the target, m
    min_distance_m: float  # no approach inside this, m
    max_speed_m_s: float  # |v| limit, m/s
    kp: float  # on the position error, (m/s)/m
    kd: float  # on the velocity error v_ff - v_drone, (m/s)/(m/s)
    ki: float  # on the position error's integral, (m/s)/(m s)
    nominal_dt_s: float  # the step of the first command (no previous one), s
    flight_height_m: float  # z setpoint = -this, m
    max_accel_m_s2: float = 5.0  # limit on the change of the commanded velocity, m/s^2
    integral_limit_m_s: float = 0.3  # |Ki * integral| at most this, m/s
    max_dt_s: float = 0.5  # longer gaps between commands are treated as this (s) for the limits
    yaw_deadband_rad: float = math.radians(3.0)  # heading errors below this are not corrected
    behind_blend_m_s: float = 4.0  # target speed of the full blend behind its velocity, m/s (0: line of sight only)
    behind_from_m_s: float = 0.3  # ... the blend starts above this target speed, m/s
    ff_caution: float = 1.0  # feed-forward gain = s^2 / (s^2 + this * velocity variance)
    ff_tau_s: float = 0.0  # low-pass time constant of the feed-forward, s (0: none)
    brake_factor: float = 3.0  # the acceleration limit times this when the commanded speed decreases
    report_after_updates: int = 5  # publish the target estimate from this many samples after a (re)start
    radial_from_range: float = 1.0  # weight of the measured planar range in the radial error (0: tracker only)
    ff_gain: float = 1.0  # feed-forward multiple of the tracked target velocity (> 1: makes up the vehicle's velocity deficit)
    lead_s: float = 0.0  # the stand-off point is taken from the target predicted this far ahead, s (the vehicle's lag)
    radial_ki: float = 0.0  # integral gain on the range error along the line of sight, (m/s)/(m s) (no reset at turns)
    radial_integral_limit_m_s: float = 0.5  # |radial_ki * its integral| at most this, m/s
    turn_reset_speed_m_s: float = 0.3  # the integral is reset when a target faster than this reverses (> 90 deg)
    range_max_age_s: float = 0.5  # the measured planar range steers the radial error for this long after its stamp, s
    yaw_min_distance_m: float = 0.2  # closer to the tracked target than this the heading is kept, m
    radial_release_m: float = 0.0  # closer than D - this (measured range): the radial integral's pull toward the target is dropped, m (0: never)
    close_kp: float = 0.0  # extra gain on the radial error while the drone is inside the following distance, (m/s)/m (0: none)
    close_from_m: float = 0.0  # ... on the part of that error beyond this, m (the range's ripple stays out of it)
    close_lead_s: float = 0.0  # ... with the range predicted this far ahead by the closing speed (drone velocity minus the tracked target's, along the line of sight; only closing counts), s (0: the range now)
    observe_max_climb_m_s: float = 0.0  # during the take-off a sample taken while the vehicle climbs faster than this is not fed to the tracker, m/s (0: every sample)
    ff_fade_m: float = 0.0  # inside the following distance the feed-forward toward the target is gone this much closer, m (0: at min_distance_m)

    @classmethod
    def from_config(cls, config: FollowerConfig) -> UwbfParams:
        return law_params(cls, config)


# the defaults of the law's own constants, by name (`uwbf tune` starts a null config field from these)
LAW_DEFAULTS: dict[str, float] = {f.name: f.default for f in fields(UwbfParams) if f.default is not MISSING}


class UwbfController:
    """Tracker-based follower law (see the module docstring)."""

    name = "uwbf"

    def __init__(self, config: FollowerConfig) -> None:
        self.config = config
        self.params = p = UwbfParams.from_config(config)
        self.tracker = TargetTracker(params_from_config(config), load_calibration(config.calibration_file))
        self._integral = VectorIntegrator(p.ki, p.integral_limit_m_s)
        self._radial = ScalarIntegrator(p.radial_ki, p.radial_integral_limit_m_s) if p.radial_ki > 0 else None
        self._ff_filter = LowPass(p.ff_tau_s) if p.ff_tau_s > 0 else None
        self._slew = SlewLimiter(p.max_accel_m_s2, p.brake_factor)
        self._turn = ReversalDetector(p.turn_reset_speed_m_s)
        self.reset()

    def reset(self) -> None:
        """Forgets the integrals, the filters and the command history; the tracker keeps its estimate (it is
        still valid after a hover) unless it was never initialized."""
        for f in (self._integral, self._radial, self._ff_filter, self._slew, self._turn):
            if f is not None:
                f.reset()
        self._t_prev: float | None = None
        self._rho_meas: float | None = None
        self._rho_stamp: float | None = None

    def on_measurement(self, m: MountedMeasurement, vehicle: VehicleState, now: float) -> ControlCommand | None:
        c = self.config
        dh = antenna_height_above_tag_m(vehicle.z_m, c.antenna_height_m, c.tag_height_m)
        r = m.range_m
        if self.tracker.calibration is not None:
            r = self.tracker.calibration.correct(r, m.aoa_rad)[0]
        self._rho_meas = planar_range_m(r, dh)
        self._rho_stamp = m.stamp
        self._update_tracker(m, vehicle)
        return self._command(vehicle, now, m.aoa_rad)

    def observe(self, m: MountedMeasurement, vehicle: VehicleState, now: float) -> None:
        """During the take-off: the tracker runs on the sample (the law's memory stays untouched), so the target
        estimate has settled when following starts instead of resting on a handful of samples then.

        With ``observe_max_climb_m_s`` set, a sample taken while the vehicle climbs faster than that is left out:
        in the climb the tag's elevation seen from the antenna sweeps through the firmware's 1-s angle average
        and PX4 tilts the vehicle, so those angles carry a transient bias (paper-real: +4 deg against a true
        -1.5 deg) that the estimate would still hold when following starts."""
        limit = self.params.observe_max_climb_m_s
        if limit > 0.0 and abs(vehicle.vz_m_s) > limit:
            return
        self._update_tracker(m, vehicle)

    def _update_tracker(self, m: MountedMeasurement, vehicle: VehicleState) -> None:
        self.tracker.update(
            m.stamp, m.range_m, m.aoa_rad, (vehicle.x_m, vehicle.y_m, vehicle.z_m), vehicle.yaw_rad, vehicle.roll_rad, vehicle.pitch_rad
        )

    def on_tick(self, vehicle: VehicleState, now: float) -> ControlCommand | None:
        return self._command(vehicle, now)

    # --------------------------------------------------------------------------------------------------
    def _command(self, vehicle: VehicleState, now: float, aoa_rad: float | None = None) -> ControlCommand | None:
        """One command from the tracker's prediction at ``now``; ``aoa_rad``: the new sample's angle (None on ticks)."""
        est = self.tracker.estimate(now)
        if est is None:
            return None
        p = self.params
        p_t, v_t, cov = est
        p_d = np.array([vehicle.x_m, vehicle.y_m])
        v_d = np.array([vehicle.vx_m_s, vehicle.vy_m_s])
        rel = p_d - p_t
        dist = float(np.hypot(rel[0], rel[1]))
        if dist > _LOS_MIN_M:
            u = rel / dist
        else:
            u = -np.array([math.cos(vehicle.yaw_rad), math.sin(vehicle.yaw_rad)])
        speed_t = float(np.hypot(v_t[0], v_t[1]))
        p_sp = p_t + p.lead_s * v_t + p.following_distance_m * self._standoff_direction(u, v_t, speed_t)
        e = self._radial_from_range(p_sp - p_d, u, v_d, v_t, now)
        dt = p.nominal_dt_s if self._t_prev is None else min(max(now - self._t_prev, 0.0), p.max_dt_s)

        # a target turning by more than 90 deg: the old integral belongs to the old direction
        if self._turn.step(v_t, speed_t):
            self._integral.reset()
        v_ff = self._feed_forward(v_t, speed_t, cov, dt, e, u, dist)
        v_pd = p.kp * e + p.kd * (v_ff - v_d)
        if p.close_kp > 0 and dist > _LOS_MIN_M:
            # inside the following distance the drone backs off harder than it closes in: a target that stops
            # (or turns back) is met by braking sooner, PX4 being slow to take a velocity change. With
            # close_lead_s the range it judges is the one predicted that far ahead at the present closing speed
            # (the drone still flies on while the tracked target has slowed: the dip to come is seen now)
            e_close = float(e @ u)
            if p.close_lead_s > 0:
                e_close += p.close_lead_s * max(float((v_t - v_d) @ u), 0.0)
            v_pd = v_pd + p.close_kp * max(e_close - p.close_from_m, 0.0) * u
        # integral of the range error along the line of sight: a steady stand-off bias (the vehicle's velocity
        # deficit on curves) in the one direction that does not turn with the target
        if self._radial is not None and dt > 0 and dist > _LOS_MIN_M:
            e_radial = float(e @ u)
            # well inside the following distance (the target stopped or turned back): the deficit the integral
            # made up for a target driving away is gone, and its pull toward the target would only deepen the dip
            if 0.0 < p.radial_release_m < e_radial and self._radial.output() < 0.0:
                self._radial.reset()
            self._radial.add(e_radial, dt)
            v_pd = v_pd + self._radial.output() * u
        v = v_ff + v_pd + self._integral.output()
        saturated = float(np.hypot(v[0], v[1])) > p.max_speed_m_s
        if not saturated and dt > 0:  # anti-windup: the integral runs only while the command is not saturated
            self._integral.add(e, dt)
            v = v_ff + v_pd + self._integral.output()
        v = self._limited(v, u, dist, dt)
        self._t_prev = now
        return self._output(v, vehicle, rel, dist, u, (p_t, v_t, cov), aoa_rad)

    def _standoff_direction(self, u: np.ndarray, v_t: np.ndarray, speed_t: float) -> np.ndarray:
        """The line of sight u, blended toward "behind the target's velocity" when it walks fast and surely
        (``behind_blend_m_s``: speed of the full blend; 0 = line of sight only)."""
        vb, v0 = self.params.behind_blend_m_s, self.params.behind_from_m_s
        if vb > 0 and speed_t > v0:
            w = min(1.0, (speed_t - v0) / max(vb - v0, 1e-3))
            behind = -v_t / speed_t
            if float(behind @ u) > 0.0:  # never swing across the target: only when the drone is already behind
                b = w * behind + (1 - w) * u
                nb = float(np.hypot(b[0], b[1]))
                if nb > 1e-6:
                    return b / nb
        return u

    def _radial_from_range(self, e: np.ndarray, u: np.ndarray, v_d: np.ndarray, v_t: np.ndarray, now: float) -> np.ndarray:
        """The error's radial part from the measured planar range (relative, immune to jumps of the drone's own
        position estimate, e.g. GPS), carried forward by the relative velocity since its stamp."""
        p = self.params
        w = p.radial_from_range
        if w > 0 and self._rho_meas is not None and self._rho_stamp is not None and now - self._rho_stamp <= p.range_max_age_s:
            rho = self._rho_meas + float((v_d - v_t) @ u) * max(now - self._rho_stamp, 0.0)
            radial = float(e @ u)
            e = e + w * ((p.following_distance_m - rho) - radial) * u
        return e

    def _feed_forward(self, v_t: np.ndarray, speed_t: float, cov: np.ndarray, dt: float, e: np.ndarray, u: np.ndarray, dist: float) -> np.ndarray:
        """The target's velocity weighted by how sure the tracker is of it (Wiener-style gain: a velocity within
        its own noise is not fed forward, it would excite the yaw/estimate loop), optionally low-passed; inside
        the following distance its part toward the target fades out (none at min_distance)."""
        p = self.params
        pv = float(cov[2, 2] + cov[3, 3]) * p.ff_caution
        k_ff = speed_t**2 / (speed_t**2 + pv) if speed_t > 0 else 0.0
        v_ff = p.ff_gain * k_ff * v_t
        if self._ff_filter is not None:  # the estimate's velocity is its noisiest part
            v_ff = self._ff_filter.step(v_ff, dt)
        dist_used = p.following_distance_m - float(e @ u) if dist > _LOS_MIN_M else dist
        fade_m = p.following_distance_m - p.min_distance_m
        if p.ff_fade_m > 0:
            fade_m = min(fade_m, p.ff_fade_m)
        if dist_used < p.following_distance_m and fade_m > 0:
            toward = -u
            a_t = float(v_ff @ toward)
            if a_t > 0:
                f = min(1.0, (p.following_distance_m - dist_used) / fade_m)
                v_ff = v_ff - f * a_t * toward
        return v_ff

    def _limited(self, v: np.ndarray, u: np.ndarray, dist: float, dt: float) -> np.ndarray:
        """The bubble (inside min_distance no velocity component toward the target), the speed limit, then the
        acceleration limit."""
        p = self.params
        if dist < p.min_distance_m:
            toward = -u
            a = float(v @ toward)
            if a > 0:
                v = v - a * toward
        s = float(np.hypot(v[0], v[1]))
        if s > p.max_speed_m_s:
            v = v * (p.max_speed_m_s / s)
        return self._slew.step(v, dt)

    def _output(self, v: np.ndarray, vehicle: VehicleState, rel: np.ndarray, dist: float, u: np.ndarray, predicted, aoa_rad: float | None) -> ControlCommand:
        """The command: velocity ``v``, the heading toward the tracked target, the law's diagnostics."""
        p = self.params
        # diagnostics: the filtered estimate at the latest measurement's stamp (FollowerStatus.measurement_age_s
        # says how old it is; the evaluation judges it against the truth then); control uses the prediction
        at_meas = self.tracker.estimate()
        p_rep, v_rep, cov_rep = at_meas if at_meas is not None else predicted
        bearing = math.atan2(-rel[1], -rel[0]) if dist > p.yaw_min_distance_m else vehicle.yaw_rad
        # a dead band on the heading: small bearing errors are left to the next sample (damps the loop
        # heading -> measurement timing -> estimate -> heading)
        if abs(wrap_pi(bearing - vehicle.yaw_rad)) < p.yaw_deadband_rad:
            bearing = vehicle.yaw_rad
        # the estimate is published once it rests on a few samples (right after a (re)start it rests on one)
        report = self.tracker.updates_since_init >= p.report_after_updates
        integral = self._integral.output()
        if self._radial is not None:
            integral = integral + self._radial.output() * u
        diag = ControllerDiagnostics(
            measured_planar_range_m=self._rho_meas,
            control_range_m=dist,
            range_error_m=dist - p.following_distance_m,
            aoa_rad=aoa_rad,
            theta_rad=bearing,
            target_x_m=float(p_rep[0]) if report else None,
            target_y_m=float(p_rep[1]) if report else None,
            target_cov_m2=(float(cov_rep[0, 0]), float(cov_rep[0, 1]), float(cov_rep[1, 1])),
            target_vx_m_s=float(v_rep[0]),
            target_vy_m_s=float(v_rep[1]),
            speed_cmd_m_s=float(v[0] * math.cos(bearing) + v[1] * math.sin(bearing)),  # along the heading
            integral_speed_m_s=float(np.hypot(integral[0], integral[1])),
        )
        return ControlCommand(vx_m_s=float(v[0]), vy_m_s=float(v[1]), z_m=-p.flight_height_m, yaw_rad=bearing, diagnostics=diag)
