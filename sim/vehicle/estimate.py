"""The published estimate: "mocap" grade (white noise on the truth) or "gps"/"px4-sitl" grade (a slow random
walk of x, y, z and yaw plus a velocity error, which the vehicle also flies on, as PX4 controls on its
estimate); with "mocap", the axes EKF2_EV_CTRL / EKF2_HGT_REF leave to GPS/baro/mag walk too. A mixin of
VehicleModel (sim/vehicle/model.py), sharing its state; ``_normals`` is the model's one noise source.
"""

from __future__ import annotations

import math

from schemas import VehicleState
from services.geometry import quat_from_euler, wrap_pi
from sim.vehicle.dynamics import AIR


def message_stamp(t: float) -> float:
    """A message stamp (s): ``t``, never negative (as max(0.0, float(t)), without the builtin call)."""
    t = float(t)
    return t if t > 0.0 else 0.0


class EstimateError:
    """The estimate's part of VehicleModel: ``state_estimate`` and the error the loops fly on (``_bias``,
    ``_bias_rate``, ``_verr``), advanced by ``_advance_estimate_error`` at 20 Hz."""

    def _init_estimate(self) -> None:
        p = self.vehicle_params
        self._bias_rate = [0.0, 0.0, 0.0, 0.0]  # m/s, rad/s
        self._bias_t: float | None = None
        self._gps = p.estimate in ("gps", "px4-sitl")
        # the walk's mean (px4-sitl: PX4 SITL's height reads high); it starts there
        self._mu = [*(float(v) for v in p.gps_offset_ned_m), 0.0] if self._gps else [0.0, 0.0, 0.0, 0.0]
        if self._gps and p.gps_offset_random_sign and any(self._mu):
            sign = 1.0 if self._rng.random() < 0.5 else -1.0
            self._mu = [sign * m for m in self._mu]
        self._bias = list(self._mu)  # x, y, z (m), yaw (rad): the error the controller flies on
        # the in-flight heading offset (px4-sitl): drawn per vehicle, approached from lift-off (see _advance_bias)
        self._yaw_off_target: float | None = None
        self._yaw_off = 0.0  # rad, the part of _bias[3] that is the offset so far
        if self._gps and (p.gps_yaw_offset_sigma_rad > 0.0 or p.gps_yaw_offset_mean_rad != 0.0):
            # from a child of the vehicle's generator, so that every other draw of the vehicle stays as it was
            try:
                g = self._rng.spawn(1)[0]
            except (AttributeError, TypeError, ValueError):  # a generator without a seed sequence
                g = self._rng
            self._yaw_off_target = p.gps_yaw_offset_mean_rad + p.gps_yaw_offset_sigma_rad * float(g.standard_normal())
        self._verr = [0.0, 0.0]  # horizontal velocity-estimate error (m/s), flown on
        self._verr_on = self._gps and any(float(v) > 0.0 for v in p.gps_velocity_sigma_m_s)
        self._walk_last = (False, False, False, False)
        self._nbuf: list[float] = []
        self._nbuf_i = 0
        self._walk_key: tuple | None = None  # (EKF2_EV_CTRL, EKF2_HGT_REF) the walk axes were computed for

    def state_estimate(self, t: float) -> VehicleState:
        """What PX4 would publish at ``t``: the estimate of the chosen grade and the commander's status."""
        p = self.vehicle_params
        att = self._att if self._att is not None else self._attitude()
        roll, pitch = att[0], att[1]
        n = self._normals(7)
        walk = self._walk_axes()
        if True in walk:
            self._advance_bias(t)
        b, br = self._bias, self._bias_rate
        sp, sv, sy = p.mocap_position_sigma_m, p.mocap_velocity_sigma_m_s, p.mocap_yaw_sigma_rad
        sg, sgv = p.gps_jitter_m, 0.01
        # per axis: vision (mocap) white noise, or the walk plus its jitter
        x = self._x + (b[0] + sg * n[0] if walk[0] else sp * n[0])
        y = self._y + (b[1] + sg * n[1] if walk[1] else sp * n[1])
        z = self._z + (b[2] + sg * n[2] if walk[2] else sp * n[2])
        vx = self._vx + (br[0] + self._verr[0] + sgv * n[3] if walk[0] else sv * n[3])
        vy = self._vy + (br[1] + self._verr[1] + sgv * n[4] if walk[1] else sv * n[4])
        vz = self._vz + (br[2] + sgv * n[5] if walk[2] else sv * n[5])
        yaw = wrap_pi(self._yaw + (b[3] + 0.002 * n[6] if walk[3] else sy * n[6]))
        batt = self.battery_remaining_frac
        # x .. vz are Python floats already (the truth, the bias and the noise all are)
        return VehicleState(
            stamp=message_stamp(t),
            x_m=x,
            y_m=y,
            z_m=z,
            vx_m_s=vx,
            vy_m_s=vy,
            vz_m_s=vz,
            q=quat_from_euler(roll, pitch, yaw),
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=yaw,
            armed=self.armed,
            flight_mode=self._nav,
            landed_state=self.landed_state,  # type: ignore[arg-type]
            battery_remaining_frac=batt,
            battery_voltage_v=p.battery_empty_v + (p.battery_full_v - p.battery_empty_v) * batt,
            home_x_m=self._home[0],
            home_y_m=self._home[1],
            home_z_m=self._home[2],
            # position_valid and link_ok: their defaults (True); fewer keywords keep the call cheap
        )

    def _est_xyz_yaw(self) -> tuple[float, float, float, float]:
        b = self._bias
        return self._x + b[0], self._y + b[1], self._z + b[2], self._yaw + b[3]

    def _walk_axes(self) -> tuple[bool, bool, bool, bool]:
        """Which of x, y, z, yaw carry the gps-grade walk: all with estimate "gps"; with "mocap", the axes the
        vision input does not cover (EKF2_EV_CTRL bits 1 horizontal, 2 vertical, 8 yaw; height needs
        EKF2_HGT_REF 3 as well), which then fall back to GPS/baro/mag."""
        if self._gps:
            return (True, True, True, True)
        px = self.params
        key = (px.get("EKF2_EV_CTRL", 15), px.get("EKF2_HGT_REF", 3))
        if key == self._walk_key:
            return self._walk_last  # the parameters are live, but rarely change
        self._walk_key = key
        ev, hgt = int(key[0]), int(key[1])
        w = (not ev & 1, not ev & 1, not (ev & 2 and hgt == 3), not ev & 8)
        if w != self._walk_last:
            # an axis that vision now covers is reset onto it (EKF reset)
            for i in range(4):
                if not w[i]:
                    self._bias[i] = 0.0
                    self._bias_rate[i] = 0.0
            self._walk_last = w
        return w

    def _advance_estimate_error(self, tn: float, h: float) -> None:
        """20 Hz (``h`` s since the last call): the gps-grade bias and velocity error the controller flies on."""
        if any(self._walk_axes()):
            self._advance_bias(tn)
        if self._verr_on and self._phase == AIR:  # on the ground PX4's velocity estimate is still (data/px4-sih: 0.01 m/s)
            p = self.vehicle_params
            phi = math.exp(-h / p.gps_velocity_tau_s)
            n = self._normals(2)
            q = math.sqrt(1.0 - phi * phi)
            sv = p.gps_velocity_sigma_m_s
            self._verr = [self._verr[0] * phi + sv[0] * q * n[0], self._verr[1] * phi + sv[1] * q * n[1]]

    def _advance_bias(self, t: float) -> None:
        """The gps-grade estimate error: a leaky integral of a Gauss-Markov rate (x, y, z, yaw), advanced to t."""
        if self._bias_t is None:
            self._bias_t = t
            return
        h_total = t - self._bias_t
        if h_total <= 0.0:
            return
        p = self.vehicle_params
        tw, tr = p.gps_walk_tau_s, p.gps_rate_tau_s
        twy = p.gps_yaw_walk_tau_s if p.gps_yaw_walk_tau_s > 0.0 else tw  # the heading's own (px4-sitl)
        tws = (tw, tw, tw, twy)
        walk = self._walk_axes()
        # stationary std of the leaky integral b' = r - b/tw of r (GM, tau tr, std sr): sr * tw * sqrt(tr/(tw+tr))
        sr = [s_ * (1.0 / (tw_ * math.sqrt(tr / (tw_ + tr)))) if w else 0.0
              for s_, w, tw_ in zip((*p.gps_position_sigma_m, p.gps_yaw_sigma_rad), walk, tws)]
        b, r, mu = self._bias, self._bias_rate, self._mu
        off = self._yaw_off_target if walk[3] else None
        while h_total > 1e-12:
            h = min(h_total, 0.05)
            phi = math.exp(-h / tr)
            q = math.sqrt(1.0 - phi * phi)
            n = self._normals(4)
            for i in range(4):
                r[i] = r[i] * phi + sr[i] * q * n[i]
                b[i] += (r[i] - (b[i] - mu[i]) / tws[i]) * h
            if off is not None and self._phase == AIR:
                # the offset approaches its target from lift-off; the walk's mean and the walk move with it, so the
                # heading error is the walk about its mean plus off * (1 - exp(-(t - t_lift-off) / tau))
                d = (off - self._yaw_off) * -math.expm1(-h / p.gps_yaw_offset_tau_s)
                self._yaw_off += d
                mu[3] += d
                b[3] += d
            h_total -= h
        self._bias_t = t

    def _normals(self, n: int) -> list[float]:
        """n standard normals from a pre-drawn block (cheaper than one rng call per use)."""
        buf, i = self._nbuf, self._nbuf_i
        if i + n > len(buf):
            buf = self._nbuf = self._rng.standard_normal(1024).tolist()
            i = 0
        self._nbuf_i = i + n
        return buf[i:i + n]
