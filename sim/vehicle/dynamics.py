"""The vehicle's motion: PX4's position and velocity loops against the airframe (fitted to the SIH,
shared/reference/px4-sih-response.md), the take-off climb, landing and free fall, wind and gusts, and the
attitude the thrust direction implies. A mixin of VehicleModel (sim/vehicle/model.py), sharing its state;
the loops fly on the estimate (sim/vehicle/estimate.py), as PX4 controls on its estimate.

Frames: world NED (x north, y east, z down; the ground is at the initial z), body FRD. Units SI.
"""

from __future__ import annotations

import math

from services.geometry import quat_from_euler, wrap_pi
from sim.vehicle import modes as M

G_M_S2 = 9.80665
MAX_SUBSTEP_S = 0.01  # longer steps are split (the loops are stiff at 0.1 s)

# phases of the physical vehicle
GROUND = "ground"  # resting on the ground (armed or not)
AIR = "air"
CONTACT = "contact"  # touched down, the land detector has not decided yet
FALL = "fall"  # disarmed in the air


class Dynamics:
    """The motion's part of VehicleModel: ``step`` (the commander's ``_supervise`` first, then the phase's
    physics) and the attitude."""

    def _init_dynamics(self, x0: float, y0: float, z0: float, yaw0: float) -> None:
        self.ground_z_m = z0
        self._x, self._y, self._z = x0, y0, z0
        self._vx = self._vy = self._vz = 0.0
        self._yaw = wrap_pi(yaw0)
        self._yaw_rate = 0.0
        self._af = self._ar = 0.0  # thrust's horizontal acceleration in the yaw frame (forward, right), m/s^2
        self._ax = self._ay = 0.0  # last true horizontal acceleration (D term), m/s^2
        self._ix = self._iy = 0.0  # horizontal velocity integrals, m/s^2
        self._phase = GROUND
        self.rejected_steps = 0
        self._stall_pending = False  # this take-off will stall (takeoff_stall_prob)
        self._stall_until = -math.inf
        self._gust = [0.0, 0.0]
        self._gust_on = self.vehicle_params.gust_sigma_m_s > 0.0
        self._slow_t = 0.0  # time accumulated for the slow (20 Hz) updates
        # the vertical setpoint's delay line (sized by the first step's dt) and its write index
        self._vz_ring: list[float] = []
        self._vz_i = 0
        # dt-dependent constants
        self._dt = -1.0
        self._t = 0.0
        self._att: tuple | None = None  # (roll, pitch, q) of the current truth, computed when first read
        self._tilt_deg: float | None = None  # MPC_TILTMAX_AIR the cached acceleration limit was computed for
        self._amax_cmd = 0.0

    def step(self, t: float, dt: float) -> None:
        """Advances the vehicle from ``t`` to ``t + dt`` (s); steps longer than 10 ms are split."""
        if not (dt > 0.0) or not math.isfinite(dt) or not math.isfinite(t):
            self.rejected_steps += 1  # a bad step is counted and ignored
            return
        if dt > MAX_SUBSTEP_S:
            n = int(math.ceil(dt / MAX_SUBSTEP_S - 1e-9))
            h = dt / n
            for i in range(n):
                self._step(t + i * h, h)
        else:
            self._step(t, dt)

    def _step(self, t: float, dt: float) -> None:
        if dt != self._dt:
            self._set_dt(dt)
        tn = t + dt
        self._supervise(tn)
        if self.armed:
            self._armed_time_s += dt
        self._slow_t += dt
        if self._slow_t >= 0.05:
            self._advance_estimate_error(tn, self._slow_t)
            if self._gust_on:
                self._advance_gust(self._slow_t)
            self._slow_t = 0.0
        ph = self._phase
        if ph == AIR:
            self._step_air(tn, dt)
        elif ph == FALL:
            self._step_fall(dt)
        elif ph == CONTACT:
            self._step_contact(tn, dt)
        self._t = tn
        self._att = None  # the attitude is recomputed when next read

    def _set_dt(self, dt: float) -> None:
        p = self.vehicle_params
        self._dt = dt
        self._a_pitch = 1.0 - math.exp(-dt / p.pitch_tau_s)
        self._a_roll = 1.0 - math.exp(-dt / p.roll_tau_s)
        self._a_zu = 1.0 - math.exp(-dt / p.z_tau_up_s)
        self._a_zd = 1.0 - math.exp(-dt / p.z_tau_down_s)
        self._a_zb = 1.0 - math.exp(-dt / p.z_tau_end_climb_s)
        self._a_yaw = 1.0 - math.exp(-dt / p.yaw_rate_tau_s)
        n = max(1, int(round(p.z_delay_s / dt)))
        old = self._vz_ring
        if len(old) == n:
            return  # same delay line: keep its contents (dt jitter)
        fill = old[self._vz_i - 1] if old else 0.0  # the newest value
        self._vz_ring = [fill] * n
        self._vz_i = 0

    def _reset_loops(self) -> None:
        self._att = None
        self._ix = self._iy = 0.0
        self._af = self._ar = 0.0
        self._ax = self._ay = 0.0
        self._vz_ring = [0.0] * len(self._vz_ring)

    def _step_fall(self, dt: float) -> None:
        c = self.vehicle_params.airframe_drag_per_s
        wx, wy = self._wind()
        self._vx += -c * (self._vx - wx) * dt
        self._vy += -c * (self._vy - wy) * dt
        self._vz += G_M_S2 * dt
        self._x += self._vx * dt
        self._y += self._vy * dt
        self._z += self._vz * dt
        self._yaw = wrap_pi(self._yaw + self._yaw_rate * dt)
        if self._z >= self.ground_z_m:
            self._z = self.ground_z_m
            self._vx = self._vy = self._vz = 0.0
            self._yaw_rate = 0.0
            self._phase = GROUND
            self._in_air = False

    def _step_contact(self, tn: float, dt: float) -> None:
        """On the ground after a touchdown: lift off again only if the setpoint asks to climb."""
        vz_sp = self._vz_setpoint(tn)
        if vz_sp < -0.2:
            self._phase = AIR
            self._step_air(tn, dt)

    def _advance_gust(self, h: float) -> None:
        """20 Hz (``h`` s since the last call): the gusts, a Gauss-Markov wind added to wind_ned_m_s."""
        p = self.vehicle_params
        phi = math.exp(-h / p.gust_tau_s)
        n = self._normals(2)
        q = p.gust_sigma_m_s * math.sqrt(1.0 - phi * phi)
        self._gust = [self._gust[0] * phi + q * n[0], self._gust[1] * phi + q * n[1]]

    def _wind(self) -> tuple[float, float]:
        w = self.vehicle_params.wind_ned_m_s
        if self._gust_on:
            return w[0] + self._gust[0], w[1] + self._gust[1]
        return w[0], w[1]

    def _vz_setpoint(self, tn: float) -> float:
        """The vertical velocity setpoint (m/s, down +) of the running mode, before the delay and the limits."""
        px = self.params
        nav = self._nav
        b = self._bias
        z_est = self._z + b[2]
        if nav == M.OFFBOARD:
            spz = self._sp_z
            if spz is None or (spz[0] is None and spz[1] is None):
                return self.vehicle_params.z_p_per_s * (self._z_hold - z_est)
            z_sp, vz_ff = spz
            if z_sp is None:
                return vz_ff
            return self.vehicle_params.z_p_per_s * (z_sp - z_est) + (vz_ff or 0.0)
        if nav == M.AUTO_LAND:
            p = self.vehicle_params
            height = self.ground_z_m - z_est
            return p.land_crawl_m_s if height < p.land_crawl_height_m else float(px["MPC_LAND_SPEED"])
        if nav in (M.POSCTL, M.ALTCTL, M.STABILIZED):
            return self.vehicle_params.posctl_descent_m_s
        # AUTO.LOITER, AUTO.RTL
        return self.vehicle_params.z_p_per_s * (self._hold[2] - z_est)

    def _accel_limit(self, tilt_max_deg: float) -> float:
        """The horizontal acceleration command limit (m/s^2): the tilt limit MPC_TILTMAX_AIR (deg) or
        max_horizontal_accel_m_s2, whichever is lower, over accel_gain; cached per tilt value."""
        if tilt_max_deg != self._tilt_deg:
            p = self.vehicle_params
            self._amax_cmd = min(p.max_horizontal_accel_m_s2, G_M_S2 * math.tan(math.radians(float(tilt_max_deg)))) / p.accel_gain
            self._tilt_deg = tilt_max_deg
        return self._amax_cmd

    def _step_air(self, tn: float, dt: float) -> None:
        p = self.vehicle_params
        px = self.params
        nav = self._nav
        b = self._bias
        x_est, y_est = self._x + b[0], self._y + b[1]
        vx, vy = self._vx, self._vy
        yaw_est = self._yaw + b[3]
        br = self._bias_rate
        vx_est, vy_est = vx + br[0] + self._verr[0], vy + br[1] + self._verr[1]

        # ---- horizontal velocity setpoint (NED)
        vsx = vsy = 0.0
        controlled = True
        if nav == M.OFFBOARD:
            s = self._sp_xy
            if s is None or (s[0] is None and s[2] is None):
                vsx = vsy = 0.0
            elif s[0] is not None:
                kp = float(px["MPC_XY_P"])
                vsx = kp * (s[0] - x_est) + (s[2] or 0.0)
                vsy = kp * (s[1] - y_est) + (s[3] or 0.0)
            else:
                vsx, vsy = s[2], s[3]
        elif nav in (M.AUTO_LOITER, M.AUTO_LAND):
            kp = float(px["MPC_XY_P"])
            vsx = kp * (self._hold[0] - x_est)
            vsy = kp * (self._hold[1] - y_est)
        elif nav == M.AUTO_RTL:
            x0, y0, _ = p.initial_position_ned_m
            kp = float(px["MPC_XY_P"])
            vsx, vsy = kp * (x0 - x_est), kp * (y0 - y_est)
            sp = math.hypot(vsx, vsy)
            if sp > 2.0:
                vsx, vsy = vsx * 2.0 / sp, vsy * 2.0 / sp
        elif nav in (M.ALTCTL, M.STABILIZED):
            controlled = False
        vmax = float(px["MPC_XY_VEL_MAX"])
        sp_norm = math.hypot(vsx, vsy)
        if sp_norm > vmax:
            vsx, vsy = vsx * vmax / sp_norm, vsy * vmax / sp_norm

        # ---- velocity PID -> acceleration setpoint (NED)
        imax = p.xy_integral_max_m_s2
        if controlled:
            kp, ki, kd = float(px["MPC_XY_VEL_P_ACC"]), float(px["MPC_XY_VEL_I_ACC"]), float(px["MPC_XY_VEL_D_ACC"])
            ex, ey = vsx - vx_est, vsy - vy_est
            ix = self._ix + ki * ex * dt
            iy = self._iy + ki * ey * dt
            if ix > imax:
                ix = imax
            elif ix < -imax:
                ix = -imax
            if iy > imax:
                iy = imax
            elif iy < -imax:
                iy = -imax
            self._ix, self._iy = ix, iy
            asx = kp * ex + ix - kd * self._ax
            asy = kp * ey + iy - kd * self._ay
        else:
            asx = asy = 0.0
        # limits on the achieved acceleration (accel_gain x the command): tilt and acceleration
        amax = self._accel_limit(px["MPC_TILTMAX_AIR"])
        an = math.hypot(asx, asy)
        if an > amax:
            asx, asy = asx * amax / an, asy * amax / an

        # ---- thrust direction lag in the yaw frame (forward, right)
        cy, sy = math.cos(yaw_est), math.sin(yaw_est)
        af = self._af + (cy * asx + sy * asy - self._af) * self._a_pitch
        ar = self._ar + (-sy * asx + cy * asy - self._ar) * self._a_roll
        self._af, self._ar = af, ar
        # while the body yaws, the thrust direction trails the rotation (yaw_coupling_s of yaw rate)
        yt = self._yaw - self._yaw_rate * p.yaw_coupling_s
        cyt, syt = math.cos(yt), math.sin(yt)
        k = p.accel_gain
        thx = k * (cyt * af - syt * ar)
        thy = k * (syt * af + cyt * ar)

        # ---- horizontal response: the fitted damping acts on the ground velocity, the wind pushes through the
        # airframe's drag
        c = p.drag_per_s
        ax = thx - c * vx
        ay = thy - c * vy
        if self._gust_on or p.wind_ned_m_s[0] or p.wind_ned_m_s[1]:
            wx, wy = self._wind()
            c1 = p.airframe_drag_per_s
            ax += c1 * wx
            ay += c1 * wy
        self._ax, self._ay = ax, ay
        self._vx = vx + ax * dt
        self._vy = vy + ay * dt
        self._x += (vx + 0.5 * ax * dt) * dt
        self._y += (vy + 0.5 * ay * dt) * dt

        # ---- vertical: P on z -> vz_sp clamped -> delay -> first order
        vz_sp = self._vz_setpoint(tn)
        up_max = float(px["MPC_Z_VEL_MAX_UP"])
        if self._takeoff_climb:
            spz = self._sp_z
            z_sp = spz[0] if spz is not None else None
            z_aim = z_sp - p.takeoff_overshoot_m if z_sp is not None else 0.0
            if nav != M.OFFBOARD or z_sp is None or abs(z_aim - (self._z + b[2])) < p.takeoff_done_m:
                self._takeoff_climb = False
            else:
                # PX4's take-off: a limited climb that eases off, on its own position gain, and (as the SIH
                # shows) ends a little above the setpoint
                tl = tn - self._t_liftoff
                up_max = min(up_max, max(p.takeoff_climb_end_m_s, p.takeoff_climb_m_s - p.takeoff_climb_decay_m_s2 * tl))
                if self._stall_pending and self.ground_z_m - (self._z + b[2]) >= p.takeoff_stall_height_m:
                    # PX4 SITL's take-off stall: the height estimate jumps up, the climb stalls
                    self._stall_pending = False
                    self._stall_until = tn + p.takeoff_stall_s
                    b[2] -= p.takeoff_stall_bias_m
                if tn < self._stall_until:
                    up_max = min(up_max, p.takeoff_stall_climb_m_s)
                vz_sp = p.takeoff_z_p_per_s * (z_aim - (self._z + b[2]))
        dn_max = float(px["MPC_Z_VEL_MAX_DN"])
        if vz_sp < -up_max:
            vz_sp = -up_max
        elif vz_sp > dn_max:
            vz_sp = dn_max
        ring = self._vz_ring
        i = self._vz_i
        vz_cmd = ring[i]
        ring[i] = vz_sp
        self._vz_i = i + 1 if i + 1 < len(ring) else 0
        # inner loop: the vertical velocity follows its (delayed) setpoint with a first-order lag
        vz = self._vz
        if vz_cmd < vz:
            a_z = self._a_zu  # more thrust
        elif vz < 0.0:
            a_z = self._a_zb  # less thrust to end a climb: the slowest (the SIH's overshoot upward)
        else:
            a_z = self._a_zd
        vz_new = vz + (vz_cmd - vz) * a_z
        self._vz = vz_new
        self._z += 0.5 * (vz + vz_new) * dt

        # ---- yaw
        spy = self._sp_yaw if nav == M.OFFBOARD else None
        rmax = math.radians(float(px["MC_YAWRATE_MAX"]))
        if spy is not None and spy[0] is not None:
            rate_sp = p.yaw_p_per_s * wrap_pi(spy[0] - yaw_est)
        elif spy is not None and spy[1] is not None:
            rate_sp = spy[1]
        elif nav in (M.AUTO_LOITER, M.AUTO_LAND, M.AUTO_RTL):
            rate_sp = p.yaw_p_per_s * wrap_pi(self._hold[3] - yaw_est)
        else:
            rate_sp = 0.0
        if rate_sp > rmax:
            rate_sp = rmax
        elif rate_sp < -rmax:
            rate_sp = -rmax
        yr = self._yaw_rate + (rate_sp - self._yaw_rate) * self._a_yaw
        self._yaw_rate = yr
        self._yaw = wrap_pi(self._yaw + yr * dt)

        # ---- ground contact
        if self._z >= self.ground_z_m and self._vz > 0.0:
            self._z = self.ground_z_m
            self._vx = self._vy = self._vz = 0.0
            self._yaw_rate = 0.0
            self._af = self._ar = 0.0
            self._phase = CONTACT
            self._t_contact = tn
            self._takeoff_climb = False

    def _attitude(self) -> tuple[float, float, tuple[float, float, float, float]]:
        """(roll, pitch, q) of the present truth, kept until the state changes (a step or a command)."""
        roll, pitch = self._roll_pitch()
        att = self._att = (roll, pitch, quat_from_euler(roll, pitch, self._yaw))
        return att

    def _roll_pitch(self) -> tuple[float, float]:
        """roll_pitch_rad, computed (see there)."""
        if self._phase != AIR:
            return 0.0, 0.0
        c1 = self.vehicle_params.airframe_drag_per_s
        wx, wy = self._wind()
        tx = self._ax + c1 * (self._vx - wx)
        ty = self._ay + c1 * (self._vy - wy)
        cy, sy = math.cos(self._yaw), math.sin(self._yaw)
        af, ar = cy * tx + sy * ty, -sy * tx + cy * ty
        pitch = -math.atan2(af, G_M_S2)
        roll = math.atan2(ar, math.hypot(af, G_M_S2))
        return roll, pitch
