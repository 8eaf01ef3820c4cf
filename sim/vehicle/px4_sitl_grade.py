"""The ``px4-sitl`` estimate grade: the simulated vehicle's estimate and take-off fitted to real PX4 SITL.

``[vehicle] estimate = "px4-sitl"`` in a scenario (e.g. sim/scenarios/paper-sim-px4.toml) applies
``PX4_SITL_VEHICLE`` (VehicleParams.from_cfg; the table's own keys override each value). The values only
(a leaf module, so that params.py can read them); the fit and its tools are in px4_sitl.py. It is the "gps"
walk (a slow random walk the controller flies on, sim/vehicle/model.py) with what real PX4 SITL (SIH
quadrotor, airframe 10040, simulated GPS / baro / magnetometer, default parameters) showed:

- the height estimate walks with a 0.3 m std over 4-7 s about the truth (effective 0.49 m, see below) (in the estimate's own frame: SIH's
  truth about the estimator's origin; PX4 holds its *estimate* at the setpoint, so the vehicle truly flies
  that much lower or higher);
- the horizontal estimate wanders by 0.11-0.20 m (std) with a 2-8 s correlation time (effective 0.125 / 0.175 m);
- the horizontal velocity estimate is off by 0.17-0.30 m/s, correlated over about 3 s, and PX4's velocity
  loop flies on it: the scatter of the true velocity response to a setpoint;
- the heading estimate walks (4.6 deg over 24 s) and takes a per-session offset in the air (EKF2 re-learns the
  magnetic declination after lift-off: N(+4.7, 2.2) deg, reached with 10 s; fitted on run-10..21's build);
- the take-off stall: in about half the take-offs (the model's p effective, see below) the true climb stalled for about 10 s while the estimate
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
    # Refitted (h19c) on the build of run-10..21 (`--fit data/px4-sitl/run-N --frame estimate`): estimate - truth
    # in the air x 0.161, y 0.184 m RMS (0.245 m horizontal; run-5..9: 0.19), z 0.35 m RMS (0.24-0.44), x, y
    # correlation 2.5-8.4 s (mean 4.3). All three are EFFECTIVE values, set so that the model's run metrics on its
    # tuning seeds 1-20 and 1001-1020 meet run-10..21's pooled ones (localization 0.326 / 0.325 m, height error
    # 0.446 / 0.459 m):
    # - x, y (0.125, 0.175) m, not the estimate's own (0.17, 0.195): with those the model's localization was 0.347
    #   (1.07x too large; real per-run localization grows with the horizontal estimate error about half as fast as
    #   the model's: least squares over run-5..21 of loc^2 on (horizontal^2, heading^2): 0.64 against the model's
    #   1.39, the heading's term alike, 0.00094 against 0.00076 per deg^2);
    # - z 0.48 m (h19c; was 0.39, fitted on run-5 / run-6): on real PX4 the true height wanders more than the estimate
    #   says (over the follows of run-5 / run-6: true height error 0.37 / 0.40 m RMS, estimate - truth 0.27 / 0.28,
    #   estimate - setpoint 0.12 / 0.14, and the last two anti-correlated, -0.84 / -0.88: the estimate sees about a
    #   third of a true excursion; run-10..21: true height error 0.46 m RMS against the estimate's 0.35). The model
    #   has no such term (its vehicle holds its estimate, so the true height error is the estimate's error): the
    #   larger walk gives the true height error, at the price of an estimate error about 0.1 m too large
    # - z refitted (session 9) to 0.49 with the stall below, on tuning seeds 1-200 and 1001-1200 against the pooled
    #   run-10..27 (all 18 runs of this build): height 0.464 / 0.460 m against the real 0.488 (0.48 gave 0.455;
    #   0.50-0.51 met the height but made range and localization 5-6 % too large and min separation 6-9 % too small)
    "gps_position_sigma_m": (0.125, 0.175, 0.49),
    # the heading estimate (frame-independent), fitted on run-10..21 (`python -m sim.vehicle.px4_sitl --fit-heading
    # data/px4-sitl/run-10 ... run-21`): the runs of the PX4 build the later runs fly on (runs 10-21: a rebuild of the
    # same commits on another machine). Its in-flight offset differs from run-1..9's: run means +4.5 deg (std 3.7)
    # against +0.2 (std 2.0; Welch t 3.3), so the equal-weight fit on run-1..21 (+2.8 deg, printed by the same tool)
    # is a mixture of two builds and fits neither. The offset is EKF2's: its 3-D magnetometer fusion learns the earth
    # field in the air, and the learned declination shifts the heading (the heading error's mean within 0.8 deg of it
    # in runs 11, 12, 14). Run-10..21 in the air (10 s after lift-off to 10 s before landing): run means -2.5..+9.8
    # deg, 6.7 deg RMS; structure function sqrt(D/2) (blind to an offset) 1.03 / 1.77 / 2.37 / 3.21 / 3.81 deg at
    # 2 / 5 / 10 / 20 / 30 s, the model's 0.98 / 1.78 / 2.53 / 3.30 / 3.72: a walk of 4.6 deg over 24 s; the offset
    # N(+4.7, 2.2) deg (the run means' spread less the walk's 3.1 deg), approached from lift-off with 10 s. Model:
    # 6.75 deg RMS in the air, run means +4.59 (std 3.71) against the real +4.47 (3.72). Was (run-1..15) 4.1 deg /
    # 16 s, N(+1.9, 2.7) deg, 8 s
    "gps_yaw_sigma_rad": 0.0802,
    "gps_yaw_walk_tau_s": 24.0,
    "gps_yaw_offset_mean_rad": 0.0822,
    "gps_yaw_offset_sigma_rad": 0.0384,
    "gps_yaw_offset_tau_s": 10.0,
    "gps_walk_tau_s": 4.5,
    "gps_rate_tau_s": 1.0,
    # the velocity estimate's own error (beyond the walk's rate, about 0.1 m/s): vx 0.17 / 0.18 / 0.18, vy 0.29 /
    # 0.26 / 0.23 m/s total (px4-sih, run-5, run-6), 2.0-3.1 s
    "gps_velocity_sigma_m_s": (0.2, 0.2),
    "gps_velocity_tau_s": 3.0,
    # the take-off stall: 14 of the 25 real take-offs known stalled (3 follows of shared/reference/px4-sitl-build.md:
    # 2; the data/px4-sih session: 0; data/px4-sitl run-1..21: 12, a follow start above 13 s: runs 2-6, 8-10, 13,
    # 15, 17, 20; `--fit-heading data/px4-sitl/run-1 ... run-21` counts them: 0.56; all builds weighted equally:
    # run-1..9 7 of 9, run-10..21 5 of 12, not a significant difference at these counts), the true climb held below
    # 1.5 m for 8.4-12.5 s (mean 10.6, run-2..6) with the estimate reading 1.6-1.8 m, 0.5-0.7 m above the truth.
    # (h19c, before the session-9 refit below) takeoff_stall_prob is EFFECTIVE: only about 0.7 of the model's stalls delay the follow past 13 s (tuning
    # seeds 1-20 + 1001-1020, the tool's criterion: 15 of 40 at p 0.56, 17 at 0.63, 20 at 0.7; presumably not those
    # where the 0.48 m height walk makes the estimate read the take-off height anyway, not checked).
    # 0.7 gives 0.50 of the take-offs (real 0.56) and a start to follow of 14.4 s (real run-5..21 14.8, run-10..21
    # 13.9; at 0.56: 12.9 s). Was 0.63 (12 of 19 counted, the 0.39 m walk)
    # takeoff_stall_s is effective: 12 s gave the real stalled follows' start (14.4-23.2 s, mean 18.8 over the 7 of
    # run-2..6, 8, 9; the model's stalled take-offs began following 17.0 s in at 10 s, seeds 1-20). Not refitted:
    # real stalled starts over run-1..21 13.1-25.3 s (mean 19.5), the model's at 12 s (seeds 1-20 / 1001-1020, p 0.56)
    # 18.8 / 18.9 s
    # Session 9 refit on all 18 runs of this build (run-10..27: 9 starts above 13 s, 7 of them at 23.4-25.3 s; every
    # real run's truth dips 0.6-0.7 m 8-14 s after lift-off, the runs differing in whether take-off was declared
    # before it): p 0.85 and 15 s, set on tuning seeds 1-200 / 1001-1200 so that the start to follow meets the
    # pooled 15.8 s (15.1 / 16.0 s; at 0.7 and 12 s: 13.7 s, 1.15x short). Pooled run-10..27 / model over the 400
    # seeds: range 0.97, localization 0.99, height 1.05, start to follow 1.01, min separation 1.03
    "takeoff_stall_prob": 0.85,
    "takeoff_stall_height_m": 1.2,
    "takeoff_stall_bias_m": 0.45,
    "takeoff_stall_climb_m_s": 0.03,
    "takeoff_stall_s": 15.0,
}
