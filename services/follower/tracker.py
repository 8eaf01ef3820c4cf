"""Target tracker: an EKF on the target's world position and velocity (NED x, y) from UWB range and AoA.

Pure: no I/O, no clock; every time is an argument (s). World = local NED, body = FRD, AoA + clockwise.

Motion model: nearly constant velocity (white acceleration, ``accel_psd_m2_s3``), optionally with the
velocity decaying to zero with time constant ``velocity_tau_s`` (so that a long dropout does not extrapolate
a walking person for tens of metres).

Measurements, per UWB sample k (one ranging block):

* slant range  r_k = |P_k - A_k| + white noise, P_k = (x, y, z_tag) the tag, A_k the antenna (world);
* AoA          a_k = 1/N sum_{j=k-N+1..k} ( asin(u_y,j / |u_j|) + w_j ),  u_j = R_j^T (P_j - A_j)

  The second line is the firmware's PAVRG-N moving average (qorvo-uart.md) of the two-antenna array's
  reading: the array measures the angle to its baseline (body y), asin(cos(el) sin(az)), which both
  undoes the elevation compression with the known heights and uses roll / pitch when given.

Choice for the moving average: an exact augmented state. The filter keeps the target positions of the
last N-1 samples and the N per-frame angle noises w_j (white, sigma = sqrt(N) * the averaged output's
sigma) in its state, so the average's lag (about half the window, 0.45 s at 10 Hz) and its correlated
noise (autocorrelation 0.9 at lag 1) are both represented exactly; no noise inflation, no ad-hoc delay.
With ``average_n = 1`` this is an ordinary polar EKF (device set to PAVRG 1).

Robustness: the joint innovation is gated on its Mahalanobis distance (chi-square); if it fails, range
alone is tried; an angle outside the working cone (|aoa| > ``aoa_cone_rad``) or None is a range-only
update; after ``reinit_after`` consecutive rejections the filter restarts from the measurement.
A Calibration (services.uwb_driver.calibration; anything with ``correct(range_m, aoa_rad)``) is
applied to each sample before it is used.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields, replace
from typing import Any, Protocol, Sequence

import numpy as np

from services.geometry import angle_difference_rad

CHI2_1DOF_999 = 10.83
CHI2_2DOF_999 = 13.82


class CalibrationLike(Protocol):
    def correct(self, range_m: float, aoa_rad: float | None) -> tuple[float, float | None]: ...


@dataclass(frozen=True)
class TrackerParams:
    """Tracker settings; units in the names. Heights are above the ground at the take-off point.

    The defaults are the follower's (FOLLOWER_PARAMS: the uwbf law's tracker and the core's guard tracker), for the
    real device: the two-antenna array reading, PAVRG 10 (the kit's default). The angle sigma and the motion
    noise were chosen on the paper-real scenario (measured CH5 model), seeds 1-3: aoa sigma 2/6 deg x accel
    0.1/0.3 (the device's angle error is mostly slow bias, not the 1.5 deg of white-looking noise it shows at
    rest). The turn-aware two-mode IMM (CV + a manoeuvre mode with 30x the acceleration density) instead of the
    NIS-triggered widening (maneuver_nis) was chosen on paper-sim seeds 1-10 (worst axis 0.164 -> 0.147 m) and
    checked on 1001-1010 (0.228 -> 0.162 m); see docs/beyond-the-paper.md.
    """

    accel_psd_m2_s3: float = 0.1  # white-acceleration spectral density q (walking person / ground robot)
    velocity_tau_s: float | None = None  # None: constant velocity; else velocity decays with this time constant
    range_sigma_m: float = 0.03  # white range noise
    aoa_sigma_rad: float = math.radians(6.0)  # std of the device's AVERAGED angle output (per-frame: * sqrt(N))
    average_n: int = 10  # firmware PAVRG (1: raw angles)
    aoa_white_sigma_rad: float = math.radians(0.5)  # white noise on the averaged output (rounding, table), keeps the
    # moving-average model from deconvolving noise it does not have
    aoa_cone_rad: float = math.radians(60.0)  # |AoA| above this: angle treated as missing
    tag_height_m: float = 0.45  # tag above ground
    antenna_height_m: float = 0.24  # antenna above the vehicle's reference point, along body -z (up)
    ground_z_m: float = 0.0  # NED z of the ground under the take-off point (0: take-off on the ground)
    gate_chi2_joint: float = CHI2_2DOF_999
    gate_chi2_range: float = CHI2_1DOF_999
    reinit_after: int = 10  # consecutive rejected samples before a restart
    maneuver_pos_sigma_m: float = 0.3  # after 2 rejected samples in a row: position covariance bumped by this^2
    maneuver_vel_sigma_m_s: float = 1.0  # ... and velocity by this^2, then the sample is tried again
    maneuver_nis: float | None = None  # an accepted joint NIS above this also widens the covariance (soft
    # manoeuvre detection: the next sample pulls harder); None: off
    cone_recover_after: int = 5  # after this many range-only samples in a row an out-of-cone angle is used again,
    cone_sigma_rad: float = math.radians(25.0)  # with this sigma (its sign still tells the side: heading recovery)
    adapt_rate: float = 0.03  # noise adaptation: EWMA rate of the normalized innovation (0: off)
    adapt_max: float = 30.0  # the measured noise variances may grow to this times the configured ones (never below)
    init_pos_sigma_m: float = 0.5
    init_vel_sigma_m_s: float = 1.0
    max_speed_m_s: float = 3.0  # velocity estimate clamped to this (m/s): a walking person or a ground robot; faster
    # estimates are a diverging filter
    # what the angle is: "array" = the two-antenna baseline reading asin(cos(el) sin(az)) (real device);
    # "planar" = the horizontal azimuth atan2(dy, dx) - yaw (the paper's simulated sensor)
    aoa_geometry: str = "array"
    # turn-aware interacting multiple model (two-mode GPB1, see TargetTracker._apply): a manoeuvre mode whose
    # white-acceleration density is ``imm_high_factor`` times accel_psd_m2_s3; None: off (plain CV EKF)
    imm_high_factor: float | None = 30.0
    imm_p_enter: float = 0.002  # per-sample probability CV -> manoeuvre
    imm_p_leave: float = 0.3  # per-sample probability manoeuvre -> CV
    # std of the height difference tag - antenna that the drone's height ESTIMATE does not know (a GPS/baro
    # estimate walks by decimetres): the expected slant range is then sqrt(planar^2 + dz^2 + sigma^2), which
    # removes the mean of the planar range's bias (the walk always lengthens the slant range). 0: a known height
    height_sigma_m: float = 0.0
    # opt-in (0: off, the follower's set): the device's slow AoA error as a first-order Gauss-Markov state b added
    # to the averaged angle, db = -b/tau dt + driving noise, stationary std ``aoa_bias_sigma_rad`` (bounded, unlike
    # a random walk); the filter then leans on the range changes and the motion model for what the angle's slow
    # part cannot tell. aoa_sigma_rad stays the fast part's std.
    aoa_bias_sigma_rad: float = 0.0
    aoa_bias_tau_s: float = 2.0
    # opt-in (gain 0: off, the follower's set): a correction of the angle by its own recent jitter. The RMS
    # difference J of consecutive received angles over the last ``aoa_jitter_window`` samples (rad) tracks the
    # slow AoA error on the real flights (the averaged angle reads low while it jitters: multipath): the angle
    # used is aoa + aoa_jitter_offset_rad + aoa_jitter_gain * J, after the calibration (fitted on a calibration
    # flight: sim/evaluate/flight_fit.fit_jitter_model)
    aoa_jitter_gain: float = 0.0
    aoa_jitter_offset_rad: float = 0.0
    aoa_jitter_window: int = 20

    def validate(self) -> None:
        checks = {
            "accel_psd_m2_s3": self.accel_psd_m2_s3 > 0,
            "range_sigma_m": self.range_sigma_m > 0,
            "aoa_sigma_rad": self.aoa_sigma_rad > 0,
            "average_n": self.average_n >= 1,
            "aoa_cone_rad": 0 < self.aoa_cone_rad <= math.pi / 2,
            "velocity_tau_s": self.velocity_tau_s is None or self.velocity_tau_s > 0,
            "reinit_after": self.reinit_after >= 1,
            "aoa_geometry": self.aoa_geometry in ("array", "planar"),
            "imm_high_factor": self.imm_high_factor is None or self.imm_high_factor > 1.0,
            "imm_p_enter": 0.0 < self.imm_p_enter < 1.0,
            "imm_p_leave": 0.0 < self.imm_p_leave < 1.0,
            "height_sigma_m": self.height_sigma_m >= 0,
            "aoa_bias_sigma_rad": self.aoa_bias_sigma_rad >= 0,
            "aoa_bias_tau_s": self.aoa_bias_tau_s > 0,
            "aoa_jitter_gain": math.isfinite(self.aoa_jitter_gain),
            "aoa_jitter_offset_rad": math.isfinite(self.aoa_jitter_offset_rad),
            "aoa_jitter_window": self.aoa_jitter_window >= 2,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"tracker setting `{name}` out of range: {getattr(self, name)!r}")


# The follower's set (the uwbf law's tracker and the core's guard tracker; FollowerConfig.tracker_* override it).
FOLLOWER_PARAMS = TrackerParams()


def params_from_config(config: Any) -> TrackerParams:
    """The follower's tracker settings for a FollowerConfig: FOLLOWER_PARAMS < the config's ``tracker_*`` fields
    (the sensor: angle geometry, moving average, angle sigma in deg, motion-model noise, IMM, height sigma; the AoA
    jitter correction's gain, window and offset in deg when the config has them); the tag and antenna heights
    always from the config (ground at the take-off point)."""
    over = {}
    for f in fields(TrackerParams):
        v = getattr(config, "tracker_" + f.name, None)
        if v is not None:
            over[f.name] = v
    if getattr(config, "tracker_aoa_sigma_deg", None) is not None:
        over["aoa_sigma_rad"] = math.radians(float(config.tracker_aoa_sigma_deg))
    if getattr(config, "tracker_aoa_jitter_offset_deg", None) is not None:
        over["aoa_jitter_offset_rad"] = math.radians(float(config.tracker_aoa_jitter_offset_deg))
    p = replace(FOLLOWER_PARAMS, **over)
    return replace(p, tag_height_m=config.tag_height_m, antenna_height_m=config.antenna_height_m, ground_z_m=0.0)


# The replay-tuned set (sim/evaluate: open loop over the paper's recorded flights, on the recorded device:
# PAVRG 10, array angle). Selected on a small grid (accel_psd 0.02/0.1/0.5, aoa sigma 3/6/10 deg, average_n 1/10)
# on flight 2024-05-27T16-30-37 calibrated from 17-13-45; the best on 17-13-45 (3 deg) gives the same figures
# within 2 mm. That choice looked at the reported flights' errors, so the replay uses it only with --no-select
# (and as the base whose AoA sigma and accel psd flight_fit's cross-validation replaces). It differs from the
# follower's set on purpose, in these fields only: a slower motion model, a larger range noise, no IMM, and the
# replay's 5 m/s speed clamp.
REPLAY_TUNED_PARAMS = replace(
    FOLLOWER_PARAMS,
    accel_psd_m2_s3=0.02,
    range_sigma_m=0.04,
    max_speed_m_s=5.0,
    imm_high_factor=None,
    imm_p_enter=0.02,
    imm_p_leave=0.2,
)


class AoaJitter:
    """The RMS difference of consecutive received angles over the last ``window`` samples (rad): the angle's own
    jitter, a signal-quality figure of the device's output (TrackerParams.aoa_jitter_*). Pure, no clock."""

    def __init__(self, window: int) -> None:
        self._sq: deque[float] = deque(maxlen=window)
        self._last: float | None = None

    def push(self, aoa_rad: float) -> float:
        """Takes the next received angle; returns the jitter so far (0 until there are two)."""
        if self._last is not None:
            d = aoa_rad - self._last
            self._sq.append(d * d)
        self._last = aoa_rad
        return math.sqrt(math.fsum(self._sq) / len(self._sq)) if self._sq else 0.0


@dataclass
class TrackerStats:
    """Innovation statistics: counts and the last normalized innovation squared (NIS)."""

    updates: int = 0  # samples accepted (joint or range alone), and the very first sample
    range_only: int = 0  # ... of them updated on the range alone (no angle, or the angle failed the gate)
    rejected: int = 0  # samples that failed both gates
    reinits: int = 0  # restarts from a measurement (after reinit_after rejections, or a lost angle)
    maneuvers: int = 0  # covariance widenings (a second surprise in a row, or the soft NIS trigger)
    bad_input: int = 0  # samples refused before the filter (not finite, no position, out of order)
    last_nis: float | None = None  # the last accepted sample's NIS (dimensionless)
    nis_sum: float = 0.0  # sum and count of the accepted samples' NIS, for mean_nis
    nis_count: int = 0
    last_innovation: tuple[float, ...] = ()  # (range m[, angle rad]) of the last accepted update

    @property
    def mean_nis(self) -> float | None:
        return self.nis_sum / self.nis_count if self.nis_count else None


@dataclass(frozen=True)
class UpdateResult:
    """What one update did: 'joint', 'range', 'rejected', 'init', 'waiting' (no angle yet) or 'bad'."""

    kind: str
    nis: float | None = None
    aoa_used: bool = False


def _rotation_rows(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[tuple[float, float, float], ...]:
    """The rows of R, v_ned = R @ v_frd (ZYX Euler angles), as float tuples."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def rotation_frd_to_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """R such that v_ned = R @ v_frd (ZYX Euler angles)."""
    return np.array(_rotation_rows(roll_rad, pitch_rad, yaw_rad))


class _Frame:
    """One sample's sensor pose: the antenna (NED, m) and the body->NED rotation, kept as plain floats (the
    per-sample maths is 2-3 dimensional: numpy on such tiny vectors costs more in calls than in arithmetic)."""

    __slots__ = ("ax", "ay", "az", "r", "ex", "ey", "ez", "yaw", "cyaw", "syaw")

    def __init__(self, antenna_ned: Sequence[float], r_body_to_ned: Sequence[Sequence[float]] | np.ndarray) -> None:
        self.ax, self.ay, self.az = float(antenna_ned[0]), float(antenna_ned[1]), float(antenna_ned[2])
        # make_frame passes a tuple of float tuples already; anything else (an ndarray) is converted
        r = r_body_to_ned if type(r_body_to_ned) is tuple else tuple(tuple(float(v) for v in row) for row in r_body_to_ned)
        self.r = r
        self.ex, self.ey, self.ez = r[0][1], r[1][1], r[2][1]  # body y axis in NED (the array's baseline)
        self.yaw = yaw = math.atan2(r[1][0], r[0][0])  # the heading of body x, rad (planar sensor, level start)
        self.cyaw, self.syaw = math.cos(yaw), math.sin(yaw)

    @property
    def antenna_ned(self) -> np.ndarray:
        return np.array([self.ax, self.ay, self.az])

    @property
    def r_body_to_ned(self) -> np.ndarray:
        return np.array(self.r)


def array_angle_rad(target_xy: Sequence[float], tag_z_ned: float, frame: _Frame) -> float:
    """What a two-antenna array along body y reads for a tag at (x, y, tag_z): asin(u_y / |u|), rad."""
    d0, d1, d2 = float(target_xy[0]) - frame.ax, float(target_xy[1]) - frame.ay, tag_z_ned - frame.az
    n = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if n < 1e-6:
        return 0.0
    s = (frame.ex * d0 + frame.ey * d1 + frame.ez * d2) / n
    return math.asin(max(-1.0, min(1.0, s)))


def _angle_and_grad(px: float, py: float, tag_z: float, frame: _Frame, planar: bool) -> tuple[float, float, float]:
    """The angle the sensor reads for a target at (px, py) (rad) and its gradient wrt (px, py) (rad/m)."""
    d0, d1, d2 = px - frame.ax, py - frame.ay, tag_z - frame.az
    if planar:
        # the paper's simulated sensor: level, atan2(dy, dx) - yaw (roll and pitch ignored); u = Rz(yaw)^T d
        cy, sy = frame.cyaw, frame.syaw
        u0 = cy * d0 + sy * d1
        u1 = -sy * d0 + cy * d1
        q = u0 * u0 + u1 * u1
        if q < 1e-12:
            return 0.0, 0.0, 0.0
        g0, g1 = -u1 / q, u0 / q  # d az / d u
        return math.atan2(u1, u0), g0 * cy - g1 * sy, g0 * sy + g1 * cy
    n2 = d0 * d0 + d1 * d1 + d2 * d2
    n = math.sqrt(n2)
    if n < 1e-6:
        return 0.0, 0.0, 0.0
    ex, ey = frame.ex, frame.ey
    s = (ex * d0 + ey * d1 + frame.ez * d2) / n
    s = max(-0.999999, min(0.999999, s))
    c = math.sqrt(1.0 - s * s)
    return math.asin(s), (ex / n - s * d0 / n2) / c, (ey / n - s * d1 / n2) / c


def _gain_inputs(S: list[list[float]]) -> tuple[list[list[float]], float] | None:
    """Closed-form inverse and determinant of a 1x1 or 2x2 innovation covariance; None if singular."""
    if len(S) == 1:
        s = S[0][0]
        if s == 0.0:
            return None
        return [[1.0 / s]], s
    (a, b), (c, d) = S
    det = a * d - b * c
    if det == 0.0:
        return None
    return [[d / det, -b / det], [-c / det, a / det]], det


def _quad(y: list[float], A: list[list[float]]) -> float:
    """y^T A y for a 1- or 2-vector."""
    if len(y) == 1:
        return y[0] * A[0][0] * y[0]
    return y[0] * (A[0][0] * y[0] + A[0][1] * y[1]) + y[1] * (A[1][0] * y[0] + A[1][1] * y[1])


def _input_ok(t: float, range_m: float | None, aoa_rad: float | None, drone_pos_ned: Sequence[float], *angles_rad: float) -> bool:
    """Finite numbers, a full position and a positive range (when there is one)."""
    vals = [t, *angles_rad, *list(drone_pos_ned)[:3]]
    if range_m is not None:
        vals.append(range_m)
    if aoa_rad is not None:
        vals.append(aoa_rad)
    return not (len(list(drone_pos_ned)) < 3 or not all(math.isfinite(v) for v in vals) or (range_m is not None and range_m <= 0))


def _add_axis_block(P: np.ndarray, pp: float, pv: float, vv: float) -> None:
    """In place: P[:4, :4] += I2 (x) [[pp, pv], [pv, vv]] on (x, y, vx, vy): x and y alike and independent."""
    P[0, 0] += pp
    P[1, 1] += pp
    P[0, 2] += pv
    P[2, 0] += pv
    P[1, 3] += pv
    P[3, 1] += pv
    P[2, 2] += vv
    P[3, 3] += vv


def _propagate_kinematics(x: np.ndarray, P: np.ndarray, a: float, b: float, q11: float, q12: float, q22: float) -> None:
    """In place: x <- F x, P <- F P F^T + Q with F = I2 (x) [[1, b], [0, a]] on (x, y, vx, vy) (the first four
    entries; P may be larger: the rest of its rows and columns are carried along) and Q = I2 (x) [[q11, q12], [q12, q22]]."""
    x[0] += b * x[2]
    x[1] += b * x[3]
    P[0:2, :] += b * P[2:4, :]  # rows, then columns
    P[:, 0:2] += b * P[:, 2:4]
    if a != 1.0:
        x[2] *= a
        x[3] *= a
        P[2:4, :] *= a
        P[:, 2:4] *= a
    _add_axis_block(P, q11, q12, q22)


class TargetTracker:
    """EKF on the target's NED (x, y, vx, vy), with the firmware's moving average in an augmented state.

    State layout: [x, y, vx, vy, past positions (N-1 x 2, newest first), per-frame angle noises (N)].
    """

    def __init__(self, params: TrackerParams | None = None, calibration: CalibrationLike | None = None) -> None:
        self.params = params or TrackerParams()
        self.params.validate()
        self.calibration = calibration
        self.stats = TrackerStats()
        n = self.params.average_n
        self._n = n
        self._ip = 4  # first past-position index
        self._iw = 4 + 2 * (n - 1)  # first noise index
        self._dim = self._iw + n
        self._ib: int | None = None  # the Gauss-Markov AoA bias state's index (last), None when off
        if self.params.aoa_bias_sigma_rad > 0:
            self._ib = self._dim
            self._dim += 1
        self.x: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self.t: float | None = None
        self._frames: deque[_Frame] = deque(maxlen=n)  # newest first; frames[0] = current sample's pose
        self._rejected_run = 0
        self._sigma_w = self.params.aoa_sigma_rad * math.sqrt(n)
        self._aoa_miss = 0  # consecutive samples whose angle failed the gate
        self._range_only_run = 0  # consecutive samples updated on the range alone
        self.updates_since_init = 0  # accepted samples since the last (re)start
        self.range_scale = 1.0  # adapted variance factors (>= 1)
        self.aoa_scale = 1.0
        self.mode_prob = np.array([1.0, 0.0])  # IMM: P(constant velocity), P(manoeuvre) after the last update
        # IMM: the manoeuvre mode's extra kinematic covariance since the last update; x and y are independent
        # and alike, so it is (pos-pos, pos-vel, vel-vel) of one axis: I2 (x) [[p, c], [c, v]]
        self._dq: tuple[float, float, float] | None = None
        # the window shifts as index permutations (new index -> old index), applied to x and to P's rows and columns
        ip, iw = self._ip, self._iw
        perm_w = list(range(self._dim))
        for j in range(1, n):
            perm_w[iw + j] = iw + j - 1
        perm_p = list(range(self._dim))
        if n > 1:
            perm_p[ip], perm_p[ip + 1] = 0, 1
            for j in range(1, n - 1):
                perm_p[ip + 2 * j], perm_p[ip + 2 * j + 1] = ip + 2 * (j - 1), ip + 2 * (j - 1) + 1
        self._perm_w = np.array(perm_w)
        self._perm_p = np.array(perm_p)
        self._planar = self.params.aoa_geometry == "planar"
        self._jitter = AoaJitter(self.params.aoa_jitter_window) if self.params.aoa_jitter_gain != 0.0 else None
        self.aoa_jitter_rad: float | None = None  # the last jitter figure (rad), None when the correction is off

    # -- geometry ----------------------------------------------------------------------------------
    @property
    def tag_z_ned(self) -> float:
        return self.params.ground_z_m - self.params.tag_height_m

    def make_frame(self, drone_pos_ned: Sequence[float], yaw_rad: float, roll_rad: float = 0.0, pitch_rad: float = 0.0) -> _Frame:
        r = _rotation_rows(roll_rad, pitch_rad, yaw_rad)
        h = -self.params.antenna_height_m  # the antenna: body (0, 0, -h) from the reference point
        p = drone_pos_ned
        return _Frame((float(p[0]) + r[0][2] * h, float(p[1]) + r[1][2] * h, float(p[2]) + r[2][2] * h), r)

    @property
    def initialized(self) -> bool:
        return self.x is not None

    def reset(self) -> None:
        self.x = None
        self.P = None
        self.t = None
        self._frames.clear()
        self._rejected_run = 0
        self.mode_prob = np.array([1.0, 0.0])
        self._dq = None

    # -- prediction --------------------------------------------------------------------------------
    def _coeffs(self, dt: float) -> tuple[float, float, float, float, float]:
        """(a, b, q11, q12, q22) of the kinematics over dt, per axis: F = [[1, b], [0, a]] on (pos, vel),
        Q = [[q11, q12], [q12, q22]]."""
        q = self.params.accel_psd_m2_s3
        tau = self.params.velocity_tau_s
        if tau is None:
            a, b = 1.0, dt
        else:
            a = math.exp(-dt / tau)
            b = tau * (1.0 - a)
        return a, b, q * dt**3 / 3.0, q * dt**2 / 2.0, q * dt

    def _transition(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(F, Q) of the 4-state kinematics over dt as matrices (the reference the structured predict is tested against)."""
        a, b, q11, q12, q22 = self._coeffs(dt)
        f = np.eye(4)
        f[0, 2] = f[1, 3] = b
        f[2, 2] = f[3, 3] = a
        qq = np.zeros((4, 4))
        for i in (0, 1):
            qq[i, i] = q11
            qq[i, i + 2] = qq[i + 2, i] = q12
            qq[i + 2, i + 2] = q22
        return f, qq

    def predict(self, t: float) -> None:
        """Advances the kinematic state to time t (s); the buffered past samples stay where they are."""
        if self.x is None or self.t is None:
            return
        dt = t - self.t
        if dt <= 0:
            return
        a, b, q11, q12, q22 = self._coeffs(dt)
        _propagate_kinematics(self.x, self.P, a, b, q11, q12, q22)
        if self._ib is not None:
            self._propagate_bias(dt)
        if self.params.imm_high_factor is not None:
            g = self.params.imm_high_factor - 1.0
            e11, e12, e22 = g * q11, g * q12, g * q22
            if self._dq is None:
                self._dq = (e11, e12, e22)
            else:
                p, c, v = self._dq  # F D F^T + extra, per axis
                self._dq = (p + 2.0 * b * c + b * b * v + e11, a * (c + b * v) + e12, a * a * v + e22)
        self.t = t
        self._clamp_speed()

    def _propagate_bias(self, dt: float) -> None:
        """The Gauss-Markov AoA bias over dt: b <- exp(-dt/tau) b, its variance pulled back to sigma^2."""
        ib, pr = self._ib, self.params
        k = math.exp(-dt / pr.aoa_bias_tau_s)
        self.x[ib] *= k
        self.P[ib, :] *= k
        self.P[:, ib] *= k
        self.P[ib, ib] += pr.aoa_bias_sigma_rad**2 * (1.0 - k * k)

    def _clamp_speed(self) -> None:
        x = self.x
        s = math.hypot(x[2], x[3])
        if s > self.params.max_speed_m_s:
            k = self.params.max_speed_m_s / s
            x[2] *= k
            x[3] *= k

    def estimate(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(pos_xy (2,), vel_xy (2,), cov (4, 4) of [x, y, vx, vy]) extrapolated to t, without changing the filter.

        None before the first sample with an angle.
        """
        if self.x is None:
            return None
        x = self.x[:4].copy()
        p = self.P[:4, :4].copy()
        if t is not None and self.t is not None and t > self.t:
            _propagate_kinematics(x, p, *self._coeffs(t - self.t))
        return x[:2], x[2:4], p

    # -- update ------------------------------------------------------------------------------------
    def _initialize(self, t: float, range_m: float, aoa_rad: float, frame: _Frame) -> None:
        pr = self.params
        dz = self.tag_z_ned - frame.az
        planar = math.sqrt(max(range_m**2 - dz**2, 0.01))
        el = math.atan2(abs(dz), planar) if self.params.aoa_geometry == "array" else 0.0
        s = max(-1.0, min(1.0, math.sin(aoa_rad) / max(math.cos(el), 1e-3)))
        az = math.asin(s)
        th = frame.yaw + az  # level approximation for the start: bearing = yaw + azimuth
        p0 = np.array([frame.ax, frame.ay]) + planar * np.array([math.cos(th), math.sin(th)])
        n = self._n
        x = np.zeros(self._dim)
        x[0:2] = p0
        for j in range(n - 1):
            x[self._ip + 2 * j : self._ip + 2 * j + 2] = p0
        P = np.zeros((self._dim, self._dim))
        sp2 = pr.init_pos_sigma_m**2
        pos_idx = [0] + [self._ip + 2 * j for j in range(n - 1)]
        for a in pos_idx:  # all past positions: the same unknown point (static start), plus a little slack
            for b in pos_idx:
                P[a, b] = P[a + 1, b + 1] = sp2
            P[a, a] += 0.01 * sp2
            P[a + 1, a + 1] += 0.01 * sp2
        P[2, 2] = P[3, 3] = pr.init_vel_sigma_m_s**2
        for j in range(n):
            P[self._iw + j, self._iw + j] = self._sigma_w**2
        if self._ib is not None:
            P[self._ib, self._ib] = pr.aoa_bias_sigma_rad**2
        self.x, self.P, self.t = x, P, t
        self._frames.clear()
        for _ in range(n):
            self._frames.append(frame)
        self._rejected_run = 0
        self._aoa_miss = 0
        self._range_only_run = 0
        self.updates_since_init = 1
        self.mode_prob = np.array([1.0, 0.0])
        self._dq = None

    def _shift_noise(self) -> None:
        """A new ranging frame: the oldest per-frame angle noise leaves the window, a fresh one enters."""
        iw = self._iw
        if self._n > 1:
            pm = self._perm_w
            self.x = self.x[pm]
            self.P = self.P[pm][:, pm]
        self.x[iw] = 0.0
        self.P[iw, :] = 0.0
        self.P[:, iw] = 0.0
        self.P[iw, iw] = self._sigma_w**2 * self.aoa_scale

    def _shift_positions(self) -> None:
        """After the update: the current position becomes the newest past position."""
        if self._n <= 1:
            return
        pm = self._perm_p
        self.x = self.x[pm]
        self.P = self.P[pm][:, pm]  # (not np.ix_: the same values in another memory layout, which changes the products' rounding)

    def _h_range(self, frame: _Frame) -> tuple[float, np.ndarray]:
        d0, d1, d2 = float(self.x[0]) - frame.ax, float(self.x[1]) - frame.ay, self.tag_z_ned - frame.az
        r = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2 + self.params.height_sigma_m**2)
        h = np.zeros(self._dim)
        if r > 1e-6:
            h[0] = d0 / r
            h[1] = d1 / r
        return r, h

    def _h_aoa(self) -> tuple[float, np.ndarray]:
        n = self._n
        h = [0.0] * self._dim
        x = self.x.tolist()
        tz = self.tag_z_ned
        planar = self._planar
        total = 0.0
        for j, frame in enumerate(self._frames):
            i = 0 if j == 0 else self._ip + 2 * (j - 1)
            a, g0, g1 = _angle_and_grad(x[i], x[i + 1], tz, frame, planar)
            total += a
            h[i] += g0 / n
            h[i + 1] += g1 / n
        iw = self._iw
        total += math.fsum(x[iw : iw + n]) if n > 1 else x[iw]
        for j in range(iw, iw + n):
            h[j] = 1.0 / n
        if self._ib is not None:
            h[self._ib] = 1.0
            return total / n + x[self._ib], np.array(h)
        return total / n, np.array(h)

    def _apply(self, z: np.ndarray, hx: np.ndarray, H: np.ndarray, R: np.ndarray, gate: float) -> float | None:
        """One EKF update if the innovation passes the gate; returns its NIS (negative: gated out, None: singular).

        With ``imm_high_factor`` set this is a two-mode GPB1 step: the prior of the manoeuvre mode is the
        CV prior plus the extra process noise accumulated since the last update (same mean: both modes are
        kinematic CV, they differ in how much the velocity may have changed); each mode is updated, weighted
        by its innovation likelihood times its Markov-predicted probability, and the two are merged (moments,
        spread of the means included). The gate accepts what either mode explains; the NIS returned is the
        CV mode's (what the soft manoeuvre detection reads).

        The measurement has one or two components: S, its inverse and determinant are closed-form floats."""
        y = z - hx
        if len(y) == 2:
            y[1] = angle_difference_rad(float(y[1]))
        yl = y.tolist()
        m = len(yl)
        Rl = R.tolist()
        PHt = self.P @ H.T  # (dim, m)
        inv = self._innovation(H, PHt, Rl)
        if inv is None:
            return None
        S, Si, detS = inv
        nis = _quad(yl, Si)
        high = self._manoeuvre_prior(H, Rl, yl)
        nis_gate = nis if high is None or not math.isfinite(high[5]) else min(nis, high[5])
        if not math.isfinite(nis_gate) or nis_gate > gate:
            return -nis_gate if math.isfinite(nis_gate) else None
        self._adapt(yl, [S[i][i] for i in range(m)])  # accepted samples only: a lost filter must not talk itself into big noise
        x1, P1 = self._kalman(y, H, R, self.P, PHt, Si, S)
        if high is not None:
            P2, PHt2, S2, S2i, detS2, nis2 = high
            x2, P2u = self._kalman(y, H, R, P2, PHt2, S2i, S2)
            self._merge_modes((x1, P1, nis, detS), (x2, P2u, nis2, detS2))
        else:
            self.x, self.P = x1, P1
        self.stats.last_innovation = tuple(yl)
        return nis

    def _manoeuvre_prior(self, H: np.ndarray, Rl: list[list[float]], yl: list[float]) -> tuple | None:
        """IMM: the manoeuvre mode's prior covariance (the CV prior plus the extra process noise since the last
        update) and its innovation terms (P2, P2 H^T, S2, S2^-1, det S2, NIS2); None without IMM or when singular."""
        if self._dq is None:
            return None
        P2 = self.P.copy()
        _add_axis_block(P2, *self._dq)
        PHt2 = P2 @ H.T
        inv2 = self._innovation(H, PHt2, Rl)
        if inv2 is None:
            return None
        S2, S2i, detS2 = inv2
        return P2, PHt2, S2, S2i, detS2, _quad(yl, S2i)

    def _merge_modes(self, cv: tuple[np.ndarray, np.ndarray, float, float], high: tuple[np.ndarray, np.ndarray, float, float]) -> None:
        """IMM: the two updated modes (x, P, NIS, det S) weighted by their innovation likelihood times the
        Markov-predicted mode probability and merged by moments (the spread of the means included)."""
        x1, P1, nis, detS = cv
        x2, P2u, nis2, detS2 = high
        pe, pl = self.params.imm_p_enter, self.params.imm_p_leave
        m0, m1 = float(self.mode_prob[0]), float(self.mode_prob[1])
        c0, c1 = m0 * (1 - pe) + m1 * pl, m0 * pe + m1 * (1 - pl)  # Markov-predicted mode probabilities
        # log-likelihoods of the innovation under each mode, relative (the common 2 pi factor cancels)
        l1 = -0.5 * nis - 0.5 * math.log(max(detS, 1e-300))
        l2 = -0.5 * nis2 - 0.5 * math.log(max(detS2, 1e-300))
        lm = max(l1, l2)
        w0, w1 = c0 * math.exp(l1 - lm), c1 * math.exp(l2 - lm)
        ws = w0 + w1
        if ws > 0 and math.isfinite(w0) and math.isfinite(w1):
            u0, u1 = w0 / ws, w1 / ws
        else:
            u0, u1 = c0, c1
        x = u0 * x1 + u1 * x2
        d1, d2 = x1 - x, x2 - x
        P = u0 * (P1 + d1[:, None] * d1) + u1 * (P2u + d2[:, None] * d2)  # the outer products, without np.outer's wrapping
        P += P.T
        P *= 0.5
        self.x, self.P = x, P
        self.mode_prob = np.array([u0, u1])
        self._dq = None

    @staticmethod
    def _innovation(H: np.ndarray, PHt: np.ndarray, Rl: list[list[float]]) -> tuple[list[list[float]], list[list[float]], float] | None:
        """(S, S^-1, det S) as float lists, S = H P H^T + R from PHt = P H^T; None if S is singular."""
        Sl = (H @ PHt).tolist()
        S = [[Sl[i][j] + Rl[i][j] for j in range(len(Sl))] for i in range(len(Sl))]
        g = _gain_inputs(S)
        if g is None:
            return None
        return S, g[0], g[1]

    def _kalman(
        self, y: np.ndarray, H: np.ndarray, R: np.ndarray, P: np.ndarray, PHt: np.ndarray, Si: list[list[float]], S: list[list[float]]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Kalman update of (self.x, P) with innovation y (Joseph form); returns the new (x, P).

        (I - K H) P (I - K H)^T + K R K^T, factored for a 1-2 row H: M = P - K (H P); Pn = M - (M H^T) K^T + K R K^T
        (H P = (P H^T)^T, P symmetric), so every product is (dim x dim) times (dim x m)."""
        K = PHt * Si[0][0] if len(Si) == 1 else PHt @ np.array(Si)  # (dim, m)
        x = self.x + K @ y
        M = P - K @ PHt.T
        Pn = M - (M @ H.T - K @ R) @ K.T
        Pn += Pn.T
        Pn *= 0.5
        return x, Pn

    def _adapt(self, yl: list[float], sl: list[float]) -> None:
        """Measured-noise adaptation: each component's normalized innovation squared ``yl[i]**2 / sl[i]`` (the
        innovation and the diagonal of S; clipped against single outliers) pulls its variance factor up or down,
        never below 1 (the configured sigma)."""
        a = self.params.adapt_rate
        if a <= 0 or self._adapting is False:
            return
        r0 = min(yl[0] * yl[0] / max(sl[0], 1e-12), 25.0)
        self.range_scale = min(max(self.range_scale * ((1 - a) + a * r0), 1.0), self.params.adapt_max)
        if len(yl) == 2:
            r1 = min(yl[1] * yl[1] / max(sl[1], 1e-12), 25.0)
            self.aoa_scale = min(max(self.aoa_scale * ((1 - a) + a * r1), 1.0), self.params.adapt_max)

    _adapting = True

    def update(
        self,
        t: float,
        range_m: float | None,
        aoa_rad: float | None,
        drone_pos_ned: Sequence[float],
        yaw_rad: float,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
    ) -> UpdateResult:
        """One UWB sample at time t (s): slant range (m), mounted body-frame AoA (rad, None: no angle),
        and the drone's pose then (NED position of the vehicle reference point, Euler angles, rad).

        The policy (what is tried, in which order, and what a rejection leads to) is here and in ``_correct``
        and ``_conclude``; the filter maths in ``_apply`` and the measurement models."""
        if not _input_ok(t, range_m, aoa_rad, drone_pos_ned, yaw_rad, roll_rad, pitch_rad):
            self.stats.bad_input += 1
            return UpdateResult("bad")
        jitter = self._jitter.push(aoa_rad) if self._jitter is not None and aoa_rad is not None else None
        if self.calibration is not None and range_m is not None:
            range_m, aoa_rad = self.calibration.correct(range_m, aoa_rad)
        if jitter is not None and aoa_rad is not None:
            self.aoa_jitter_rad = jitter
            aoa_rad += self.params.aoa_jitter_offset_rad + self.params.aoa_jitter_gain * jitter
        aoa_rad, cone_extra = self._cone_policy(aoa_rad)
        frame = self.make_frame(drone_pos_ned, yaw_rad, roll_rad, pitch_rad)
        if range_m is None:
            self.predict(t)
            return UpdateResult("waiting" if self.x is None else "rejected")
        if self.x is None:
            if aoa_rad is None:
                return UpdateResult("waiting")
            self._initialize(t, range_m, aoa_rad, frame)
            self.stats.updates += 1
            return UpdateResult("init", aoa_used=True)
        if t < self.t:  # out of order: too late to use
            self.stats.bad_input += 1
            return UpdateResult("bad")
        self.predict(t)
        self._shift_noise()
        self._frames.appendleft(frame)
        result = self._correct(range_m, aoa_rad, cone_extra, frame)
        return self._conclude(result, t, range_m, aoa_rad, frame)

    def _cone_policy(self, aoa_rad: float | None) -> tuple[float | None, float]:
        """(the angle to use or None, extra angle variance rad^2): an angle outside the working cone is dropped,
        unless the filter has run on the range alone for ``cone_recover_after`` samples: then it is used weakly
        (its sign still tells the side, so the heading can come back)."""
        pr = self.params
        if aoa_rad is not None and abs(aoa_rad) > pr.aoa_cone_rad:
            if self._range_only_run >= pr.cone_recover_after:
                return aoa_rad, pr.cone_sigma_rad**2
            return None, 0.0
        return aoa_rad, 0.0

    def _correct(self, range_m: float, aoa_rad: float | None, cone_extra: float, frame: _Frame) -> UpdateResult:
        """The measurement update: range and angle jointly (a second surprise in a row widens the covariance and
        tries again), else the range alone."""
        pr = self.params
        rr = pr.range_sigma_m**2 * self.range_scale
        r_hat, h_r = self._h_range(frame)
        if aoa_rad is not None:
            z, hx, H, R = self._joint_model(range_m, aoa_rad, rr, cone_extra, r_hat, h_r)
            nis = self._apply(z, hx, H, R, pr.gate_chi2_joint)
            if (nis is None or nis < 0) and self._aoa_miss >= 1:
                # a second surprise in a row: more likely a manoeuvre than an outlier; widen and retry
                self._widen(1.0)
                self._adapting = False
                nis = self._apply(z, hx, H, R, pr.gate_chi2_joint)
                self._adapting = True
            if nis is not None and nis >= 0:
                self._aoa_miss = 0
                if pr.maneuver_nis is not None and nis > pr.maneuver_nis:
                    self._widen(min(1.0, (nis - pr.maneuver_nis) / pr.maneuver_nis))
                return UpdateResult("joint", nis, True)
            self._aoa_miss += 1
        nis = self._apply(np.array([range_m]), np.array([r_hat]), h_r[None, :], np.array([[rr]]), pr.gate_chi2_range)
        if nis is not None and nis >= 0:
            self.stats.range_only += 1
            return UpdateResult("range", nis, False)
        return UpdateResult("rejected", None if nis is None else -nis)

    def _conclude(self, result: UpdateResult, t: float, range_m: float, aoa_rad: float | None, frame: _Frame) -> UpdateResult:
        """After the measurement update: the counters, the restart rules, the window shift."""
        pr = self.params
        if result.kind == "rejected":
            self.stats.rejected += 1
            self._rejected_run += 1
            self._shift_positions()
            if self._rejected_run >= pr.reinit_after and aoa_rad is not None:
                return self._restart(t, range_m, aoa_rad, frame)
            return result
        self._rejected_run = 0
        self._range_only_run = self._range_only_run + 1 if result.kind == "range" else 0
        self.updates_since_init += 1
        if aoa_rad is not None and self._aoa_miss >= pr.reinit_after:
            # the range fits but the angle has disagreed for a second: the filter is lost on its range ring
            return self._restart(t, range_m, aoa_rad, frame)
        self.stats.updates += 1
        self.stats.last_nis = result.nis
        if result.nis is not None:
            self.stats.nis_sum += result.nis
            self.stats.nis_count += 1
        self._clamp_speed()
        self._shift_positions()
        return result

    def _restart(self, t: float, range_m: float, aoa_rad: float, frame: _Frame) -> UpdateResult:
        self._initialize(t, range_m, aoa_rad, frame)
        self.stats.reinits += 1
        return UpdateResult("init", aoa_used=True)

    def _joint_model(
        self, range_m: float, aoa_rad: float, rr: float, cone_extra: float, r_hat: float, h_r: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(z, h(x), H, R) of the joint range + averaged-angle measurement. The angle's own noise is the white
        part on the averaged output (the per-frame noises are states) plus ``cone_extra`` (rad^2)."""
        a_hat, h_a = self._h_aoa()
        z = np.array([range_m, aoa_rad])
        hx = np.array([r_hat, a_hat])
        H = np.array((h_r, h_a))
        ra = (max(self.params.aoa_white_sigma_rad**2, 1e-10) * self.aoa_scale if self._n > 1 else 0.0) + cone_extra
        R = np.array([[rr, 0.0], [0.0, ra]])
        return z, hx, H, R

    def _widen(self, k: float) -> None:
        """Manoeuvre: the position covariance bumped by k * maneuver_pos_sigma^2, the velocity's by k * maneuver_vel_sigma^2."""
        pr = self.params
        self.P[0, 0] += k * pr.maneuver_pos_sigma_m**2
        self.P[1, 1] += k * pr.maneuver_pos_sigma_m**2
        self.P[2, 2] += k * pr.maneuver_vel_sigma_m_s**2
        self.P[3, 3] += k * pr.maneuver_vel_sigma_m_s**2
        self.stats.maneuvers += 1

    def skip_frame(self, t: float, drone_pos_ned: Sequence[float], yaw_rad: float, roll_rad: float = 0.0, pitch_rad: float = 0.0) -> None:
        """A ranging frame the firmware averaged but we never received (e.g. a logger that missed a line):
        the window moves on without a measurement."""
        if self.x is None or self.t is None or t < self.t:
            return
        self.predict(t)
        self._shift_noise()
        self._frames.appendleft(self.make_frame(drone_pos_ned, yaw_rad, roll_rad, pitch_rad))
        self._shift_positions()

    def covariance_xy(self) -> tuple[float, float, float] | None:
        """(xx, xy, yy) position covariance now, m^2 (FollowerStatus.target_cov_m2)."""
        if self.P is None:
            return None
        return float(self.P[0, 0]), float(self.P[0, 1]), float(self.P[1, 1])

    def info(self) -> dict[str, Any]:
        s = self.stats
        return {
            "updates": s.updates,
            "range_only": s.range_only,
            "rejected": s.rejected,
            "reinits": s.reinits,
            "maneuvers": s.maneuvers,
            "range_scale": self.range_scale,
            "aoa_scale": self.aoa_scale,
            "bad_input": s.bad_input,
            "mean_nis": s.mean_nis,
            "p_maneuver": float(self.mode_prob[1]),
        }
