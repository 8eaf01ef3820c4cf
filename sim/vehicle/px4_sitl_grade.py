"""The ``px4-sitl`` estimate grade: the simulated vehicle's estimate and take-off fitted to real PX4 SITL.

``[vehicle] estimate = "px4-sitl"`` in a scenario (e.g. sim/scenarios/paper-sim-px4.toml) applies
``PX4_SITL_VEHICLE`` (VehicleParams.from_cfg; the table's own keys override each value). The values only
(a leaf module, so that params.py can read them); the fit and its tools are in px4_sitl.py. It is the "gps"
walk (a slow random walk the controller flies on, sim/vehicle/model.py) with what real PX4 SITL (SIH
quadrotor, airframe 10040, simulated GPS / baro / magnetometer, default parameters) showed:

- the height estimate walks with a 0.3 m std over 4-7 s about the truth (in the estimate's own frame: SIH's
  truth about the estimator's origin; PX4 holds its *estimate* at the setpoint, so the vehicle truly flies
  that much lower or higher);
- the horizontal estimate wanders by 0.11-0.20 m (std) with a 2-4 s correlation time;
- the horizontal velocity estimate is off by 0.17-0.30 m/s, correlated over about 3 s, and PX4's velocity
  loop flies on it: the scatter of the true velocity response to a setpoint;
- the heading estimate walks (4 deg over 16 s) and takes a per-session offset in the air (EKF2 re-learns the
  magnetic declination after lift-off: N(+1.9, 2.7) deg, reached with 8 s);
- the take-off stall: in most take-offs (12 of 19) the true climb stalled for about 10 s while the estimate
  read 1.6-1.8 m, 0.5-0.7 m above the truth, so following began about 10 s later and lower.

Fitted on data/px4-sitl/ (see its README: which runs, the fit script ``python -m sim.vehicle.px4_sitl
--fit DIR``) and data/px4-sih/ (the real SITL session of the vehicle-model fit). Every number is NED and SI.
"""

from __future__ import annotations

# the fitted values (README of data/px4-sitl/ has the provenance of each)
PX4_SITL_VEHICLE: dict = {
    "estimate": "px4-sitl",
    # estimate - truth IN THE ESTIMATE'S FRAME (SIH's global truth about the estimator's origin, as px4-gateway
    # --sim-truth gives it live; data/px4-sitl run-5 / run-6, in the air 10 s after lift-off to 10 s before the
    # landing): x +0.03 / +0.07, y +0.02 / -0.01, z -0.02 / -0.04 m mean. The 0.41-0.53 m height "offset" of the
    # earlier fit (SIH's own local frame: data/px4-sih, run-1) was the offset between SIH's origin and the
    # estimator's (-0.105, +0.133, -0.513 m in both new sessions, constant over each), not an estimate error
    "gps_offset_ned_m": (0.0, 0.0, -0.03),
    "gps_offset_random_sign": False,
    # std (frame-independent, so the SIH-frame sessions count too): x 0.13 (px4-sih) / 0.11 / 0.12, y 0.20 /
    # 0.17 / 0.15, z 0.33 (px4-sih) / 0.29 (run-1) / 0.26 / 0.33 m; correlation x, y 2.1-3.8 s, z 4.4-7.4 s.
    # z is an EFFECTIVE 0.39 m, not the estimate's 0.30: on real PX4 the true height wanders more than the
    # estimate says (over the follows of run-5 / run-6: true height error 0.37 / 0.40 m RMS, estimate - truth
    # 0.27 / 0.28, estimate - setpoint 0.12 / 0.14, and the last two anti-correlated, -0.84 / -0.88: the estimate
    # sees about a third of a true excursion). The model has no such term (its vehicle holds its estimate, so
    # the true height error is the estimate's error): the larger walk gives the true height error of the fit
    # runs (0.39 m against 0.30 m at sigma 0.30, seeds 1-20), at the price of an estimate error 0.1 m too large
    "gps_position_sigma_m": (0.115, 0.16, 0.39),
    # the heading estimate (frame-independent), fitted on run-1..15 (`python -m sim.vehicle.px4_sitl --fit-heading
    # data/px4-sitl/run-1 ... run-15`): in the air (10 s after lift-off to 10 s before landing) 5.1 deg RMS over
    # the 15 runs, a slow walk plus a per-session offset. The offset is EKF2's: its 3-D magnetometer fusion learns
    # the earth field in the air, and the learned declination shifts the heading (runs 11, 12, 14: +6.4..+7.6 deg,
    # the heading error's mean within 0.8 deg). Per-run means -2.5..+8.4 deg (mean +1.85, std 3.58; on the ground
    # 0.0 +- 0.3 deg); the walk from the structure function sqrt(D/2) (blind to an offset: 1.1 / 1.9 / 2.4 / 3.1 /
    # 3.8 deg at 2 / 5 / 10 / 20 / 30 s): 4.1 deg over 16 s (the earlier shared 4.5 s was too fast: 1/e times about
    # zero 5-22 s); the offset: mean +1.9, std 2.7 deg (the run means' spread less the walk's 2.4 deg), approached
    # from lift-off with 8 s (least squares over the runs). Model: 5.1 deg RMS in the air, run means' std 3.5 deg
    "gps_yaw_sigma_rad": 0.0711,
    "gps_yaw_walk_tau_s": 16.0,
    "gps_yaw_offset_mean_rad": 0.0333,
    "gps_yaw_offset_sigma_rad": 0.0474,
    "gps_yaw_offset_tau_s": 8.0,
    "gps_walk_tau_s": 4.5,
    "gps_rate_tau_s": 1.0,
    # the velocity estimate's own error (beyond the walk's rate, about 0.1 m/s): vx 0.17 / 0.18 / 0.18, vy 0.29 /
    # 0.26 / 0.23 m/s total (px4-sih, run-5, run-6), 2.0-3.1 s
    "gps_velocity_sigma_m_s": (0.2, 0.2),
    "gps_velocity_tau_s": 3.0,
    # the take-off stall: 12 of the 19 real take-offs known stalled (3 follows of shared/reference/px4-sitl-build.md:
    # 2; the data/px4-sih session: 0; data/px4-sitl run-1..15: 10, a follow start above 13 s: runs 2-6, 8-10, 13,
    # 15; `--fit-heading` counts them), the true climb held below 1.5 m for 8.4-12.5 s (mean 10.6, run-2..6) with
    # the estimate reading 1.6-1.8 m, 0.5-0.7 m above the truth (estimate frame).
    # takeoff_stall_s is effective: 12 s gave the real stalled follows' start (14.4-23.2 s, mean 18.8 over the 7 of
    # run-2..6, 8, 9; the model's stalled take-offs began following 17.0 s in at 10 s, seeds 1-20). Not refitted on
    # run-1..15 (stalled starts 14.4-25.3 s, mean 19.7): the model's (seeds 1-20, follow start > 13 s) 17.9 at 12 s,
    # 18.6 at 14 s (only the longest stalls move); all starts 13.8 / 14.2 s against the real 16.3
    "takeoff_stall_prob": 0.63,
    "takeoff_stall_height_m": 1.2,
    "takeoff_stall_bias_m": 0.45,
    "takeoff_stall_climb_m_s": 0.03,
    "takeoff_stall_s": 12.0,
}
