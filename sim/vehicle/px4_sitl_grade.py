"""The ``px4-sitl`` estimate grade: the simulated vehicle's estimate and take-off fitted to real PX4 SITL.

``[vehicle] estimate = "px4-sitl"`` in a scenario (e.g. sim/scenarios/paper-sim-px4.toml) applies
``PX4_SITL_VEHICLE`` (VehicleParams.from_cfg; the table's own keys override each value). The values only
(a leaf module, so that params.py can read them); the fit and its tools are in px4_sitl.py. It is the "gps"
walk (a slow random walk the controller flies on, sim/vehicle/model.py) with what real PX4 SITL (SIH
quadrotor, airframe 10040, simulated GPS / baro / magnetometer, default parameters) showed:

- the height estimate is off by about 0.45 m for a whole session (0.41 m high in one, 0.49 m low in another;
  the sign is drawn per seed), walking about that with a 0.3 m std over 6-7 s (PX4 holds its *estimate* at the
  setpoint, so the vehicle truly flies that much lower or higher);
- the horizontal estimate wanders by 0.13-0.21 m (std) with a 4 s correlation time;
- the horizontal velocity estimate is off by 0.17-0.30 m/s, correlated over about 3 s, and PX4's velocity
  loop flies on it: the scatter of the true velocity response to a setpoint;
- the take-off stall: in some take-offs the true height stalled near 0.8 m for about 10 s while the estimate
  read 1.6-1.8 m, so following began about 10 s later and lower.

Fitted on data/px4-sitl/ (see its README: which runs, the fit script ``python -m sim.vehicle.px4_sitl
--fit DIR``) and data/px4-sih/ (the real SITL session of the vehicle-model fit). Every number is NED and SI.
"""

from __future__ import annotations

# the fitted values (README of data/px4-sitl/ has the provenance of each)
PX4_SITL_VEHICLE: dict = {
    "estimate": "px4-sitl",
    # estimate - truth over the flight (data/px4-sih, 32-154 s in the air): x +0.05 / y -0.20 / z -0.43 m mean,
    # std 0.13 / 0.21 / 0.34 m, correlation 3.7 / 4.1 / 6.5 s. The horizontal mean is that session's GPS
    # offset (random per session): it goes into the walk's std, not its mean; the height's is systematic
    "gps_offset_ned_m": (0.0, 0.0, -0.41),
    # ... but its sign is the session's: 0.41 m high in data/px4-sih, 0.49 m low in the fit run of
    # data/px4-sitl (run-1); the magnitude, std and correlation time agreed (0.33 / 0.29 m, 6.4 / 7.4 s)
    "gps_offset_random_sign": True,
    "gps_position_sigma_m": (0.17, 0.17, 0.30),
    "gps_walk_tau_s": 4.5,
    "gps_rate_tau_s": 1.0,
    # the velocity estimate's own error (beyond the walk's rate, about 0.1 m/s): 0.17 / 0.30 m/s total, 3 s
    "gps_velocity_sigma_m_s": (0.2, 0.2),
    "gps_velocity_tau_s": 3.0,
    # the take-off stall: 2 of the 4 real take-offs known (3 follows of shared/reference/px4-sitl-build.md and
    # the data/px4-sih session) stalled
    "takeoff_stall_prob": 0.5,
    "takeoff_stall_height_m": 1.2,
    "takeoff_stall_bias_m": 0.45,
    "takeoff_stall_climb_m_s": 0.03,
    "takeoff_stall_s": 10.0,
}
