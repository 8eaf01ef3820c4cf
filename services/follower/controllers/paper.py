"""The seed paper's control law (Sec. II.A, eqs. 3, 6, 7, 8), with the real node's latch and heading decimation.

rho* = sqrt(rho^2 - dh^2), dh = (-z_ned + h_d) - h_t                       (eq. 3; none when rho <= |dh|)
d_k = rho* - rho_w;  I_k = I_{k-1} + d_k
V_s = Kp d_k + Kd (d_k - d_{k-1}) / dt + Ki I_k dt, dt = stamp_k - stamp_{k-1}  (eq. 6; first sample: no derivative)
theta = alpha + psi                                                        (eq. 8)
(vx, vy) = V_s (cos theta, sin theta) in NED                               (eq. 7); yaw setpoint theta; z = -z_w
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from schemas.vehicle import VehicleState
from services.follower.config import FollowerConfig
from services.follower.controllers import law_params, load_calibration
from services.follower.controllers.base import ControlCommand, ControllerDiagnostics, MountedMeasurement
from services.geometry import antenna_height_above_tag_m, planar_range_m, wrap_pi


@dataclass(frozen=True)
class PaperParams:
    """The paper law's parameters (the FollowerConfig fields of the same names); units in the names. The
    mounting (antenna and tag heights, AoA sign, antenna yaw offset, calibration) is the config's."""

    following_distance_m: float  # rho_w, the wanted planar range, m
    flight_height_m: float  # z_w: z setpoint = -this, m
    kp: float  # eq. 6, (m/s)/m
    kd: float  # eq. 6, (m/s)/(m/s)
    ki: float  # eq. 6, (m/s)/(m s)
    nominal_dt_s: float  # the integral's dt on a first sample (no previous stamp), s
    integral_latch_m: float | None  # the integral switches on the first time |d| <= this, m; None: always on
    heading_every_n: int  # the AoA sets the bearing every n-th step (else theta = yaw)

    @classmethod
    def from_config(cls, config: FollowerConfig) -> PaperParams:
        return law_params(cls, config)


def pid_speed_m_s(kp: float, kd: float, ki: float, d_m: float, d_prev_m: float | None, integral_m: float, dt_s: float | None, integral_dt_s: float) -> float:
    """Eq. 6: V_s, m/s. No derivative term when there is no previous error or dt is unknown."""
    v = kp * d_m + ki * integral_m * integral_dt_s
    if d_prev_m is not None and dt_s is not None and dt_s > 0.0:
        v += kd * (d_m - d_prev_m) / dt_s
    return v


class PaperController:
    """The paper's law. State: previous error and stamp, integral I_k, latch, step counter.

    With ``calibration_file`` set (an extension; the paper had none) the slant range and the antenna-frame
    AoA are corrected before the law.
    """

    name = "paper"

    def __init__(self, config: FollowerConfig) -> None:
        self.config = config
        self.params = PaperParams.from_config(config)
        self.calibration = load_calibration(config.calibration_file)
        self.reset()

    def _corrected(self, m: MountedMeasurement) -> tuple[float, float | None]:
        """(slant range m, body-frame AoA rad or None) after the calibration, if any."""
        if self.calibration is None:
            return m.range_m, m.aoa_rad
        c = self.config
        # undo the mounting: the tables are over the antenna's own angle
        aoa_antenna = None if m.aoa_rad is None else c.aoa_sign * wrap_pi(m.aoa_rad - c.antenna_yaw_offset_rad)
        range_m, aoa_antenna = self.calibration.correct(m.range_m, aoa_antenna)
        aoa_body = None if aoa_antenna is None else wrap_pi(c.aoa_sign * aoa_antenna + c.antenna_yaw_offset_rad)
        return range_m, aoa_body

    def reset(self) -> None:
        self._d_prev: float | None = None
        self._stamp_prev: float | None = None
        self._integral_m = 0.0
        self._integral_on = self.params.integral_latch_m is None
        self._steps = 0

    def observe(self, m: MountedMeasurement, vehicle: VehicleState, now: float) -> None:
        """The paper's law has no estimator: nothing to warm up."""

    def on_tick(self, vehicle: VehicleState, now: float) -> ControlCommand | None:
        return None  # the paper's law acts on measurements only

    def _step_dt(self, stamp: float) -> float | None:
        """The time since the previous sample, s; None for the first sample or a stamp not after it."""
        dt = None if self._stamp_prev is None else stamp - self._stamp_prev
        if dt is not None and dt <= 0.0:
            return None
        return dt

    def _integrate(self, d: float) -> None:
        """I_k = I_{k-1} + d_k, once the latch is on (always without a latch)."""
        latch = self.params.integral_latch_m
        if not self._integral_on and latch is not None and abs(d) <= latch:
            self._integral_on = True  # the real node: switched on once, kept on
        if self._integral_on:
            self._integral_m += d

    def on_measurement(self, m: MountedMeasurement, vehicle: VehicleState, now: float) -> ControlCommand | None:
        c, p = self.config, self.params
        z_cmd = -p.flight_height_m
        yaw = vehicle.yaw_rad
        range_m, aoa_rad = self._corrected(m)
        dh = antenna_height_above_tag_m(vehicle.z_m, c.antenna_height_m, c.tag_height_m)
        rho = planar_range_m(range_m, dh)
        bearing = None if aoa_rad is None else wrap_pi(aoa_rad + yaw)  # eq. 8 with the measured angle
        if rho is None:
            # the tag is (nearly) below the antenna: no planar range; hold still, keep the heading
            diag = ControllerDiagnostics(aoa_rad=aoa_rad, theta_rad=bearing, speed_cmd_m_s=0.0, integral_sum_m=self._integral_m)
            return ControlCommand(vx_m_s=0.0, vy_m_s=0.0, z_m=z_cmd, yaw_rad=yaw, diagnostics=diag)
        d = rho - p.following_distance_m
        dt = self._step_dt(m.stamp)
        self._integrate(d)
        integral_dt = dt if dt is not None else p.nominal_dt_s
        v_s = pid_speed_m_s(p.kp, p.kd, p.ki, d, self._d_prev, self._integral_m, dt, integral_dt)
        use_aoa = bearing is not None and self._steps % p.heading_every_n == 0
        theta = bearing if use_aoa else wrap_pi(yaw)
        self._steps += 1
        self._d_prev = d
        self._stamp_prev = m.stamp
        vx = v_s * math.cos(theta)
        vy = v_s * math.sin(theta)
        diag = ControllerDiagnostics(
            measured_planar_range_m=rho,
            control_range_m=rho,
            range_error_m=d,
            aoa_rad=aoa_rad,
            theta_rad=theta,
            target_x_m=None if bearing is None else vehicle.x_m + rho * math.cos(bearing),
            target_y_m=None if bearing is None else vehicle.y_m + rho * math.sin(bearing),
            speed_cmd_m_s=v_s,
            integral_speed_m_s=abs(p.ki * self._integral_m * integral_dt),  # the integral term of eq. 6
            integral_sum_m=self._integral_m,
        )
        return ControlCommand(vx_m_s=vx, vy_m_s=vy, z_m=z_cmd, yaw_rad=theta, diagnostics=diag)
