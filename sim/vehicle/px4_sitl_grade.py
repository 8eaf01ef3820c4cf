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
- the take-off stall: in most take-offs (7 of 10) the true climb stalled for about 10 s while the estimate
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
    # the heading estimate (frame-independent): estimate - truth in the air 4.5 / 5.8 / 3.9 / 4.7 / 2.9 / 2.7 deg RMS
    # (run-1..6), 4.2 deg over the six, correlated over 4-18 s; the gps grade's 6.2 deg (a 12 s hover) was too much
    # for these follows: at 1.5 m it turns the relative position by 0.16 m instead of 0.11 m
    "gps_yaw_sigma_rad": 0.0733,
    "gps_walk_tau_s": 4.5,
    "gps_rate_tau_s": 1.0,
    # the velocity estimate's own error (beyond the walk's rate, about 0.1 m/s): vx 0.17 / 0.18 / 0.18, vy 0.29 /
    # 0.26 / 0.23 m/s total (px4-sih, run-5, run-6), 2.0-3.1 s
    "gps_velocity_sigma_m_s": (0.2, 0.2),
    "gps_velocity_tau_s": 3.0,
    # the take-off stall: 7 of the 10 real take-offs known stalled (3 follows of shared/reference/px4-sitl-build.md:
    # 2; the data/px4-sih session: 0; data/px4-sitl run-1..6: 5, all but run-1), the true climb held below 1.5 m
    # for 8.4-12.5 s (mean 10.6) with the estimate reading 1.6-1.8 m, 0.5-0.7 m above the truth (estimate frame).
    # takeoff_stall_s is effective: 12 s gives the real stalled follows' start (14.4-23.2 s, mean 18.8 over the 7;
    # the model's stalled take-offs began following 17.0 s in at 10 s, seeds 1-20)
    "takeoff_stall_prob": 0.7,
    "takeoff_stall_height_m": 1.2,
    "takeoff_stall_bias_m": 0.45,
    "takeoff_stall_climb_m_s": 0.03,
    "takeoff_stall_s": 12.0,
}
