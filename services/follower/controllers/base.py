"""What a control law sees and returns: MountedMeasurement in, ControlCommand out (the Controller protocol).

Frames: world = local NED, body FRD; angles rad, yaw 0 north + clockwise, AoA 0 ahead + clockwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from schemas.vehicle import VehicleState


@dataclass(frozen=True)
class MountedMeasurement:
    """One valid UWB sample after the mounting was applied.

    stamp: s (deployment time base); block: ranging block index; range_m: SLANT range, m; aoa_rad: bearing of
    the tag in the body frame FRD (after AoA sign and antenna yaw offset), rad, + clockwise, None when the
    angle is not valid; tag: the tag's address.
    """

    stamp: float
    block: int
    range_m: float
    aoa_rad: float | None
    tag: str = "0x0001"


@dataclass(frozen=True)
class ControllerDiagnostics:
    """What a control law knows about its latest step, for FollowerStatus (one meaning per field, whatever the law).

    None: the law does not know the quantity now. World frame local NED; angles rad; the commanded z and the
    commanded velocity are not here (they are the ControlCommand's own fields).

    measured_planar_range_m: planar range rho* from the LATEST measurement's slant range (eq. 3, after the
        law's range calibration if it applies one), m; None when rho <= |dh| or before a measurement.
    control_range_m: the planar range the law controlled on, m: the measured rho* (paper law) or the
        tracker's predicted drone-target distance at ``now`` (uwbf law). The min-distance bubble reads it.
    range_error_m: control_range_m - following_distance_m, m (+: too far).
    aoa_rad: AoA of the latest measurement after the mounting (and the law's calibration), body FRD, rad,
        + clockwise; None on steps without a new measurement or without a valid angle.
    theta_rad: the bearing the law commanded along and its heading setpoint, NED, rad (paper eq. 8: yaw + AoA;
        the held heading on steps without a fresh angle).
    target_x_m, target_y_m: the target's position estimate, NED, m; target_cov_m2: its covariance (xx, xy, yy),
        m^2; target_vx_m_s, target_vy_m_s: its velocity estimate, NED, m/s.
    speed_cmd_m_s: V_s, the law's commanded horizontal speed along theta_rad, m/s (+: along theta; paper eq. 6).
    integral_speed_m_s: magnitude of the law's integral terms' contribution to the commanded velocity, m/s (>= 0).
    integral_sum_m: the paper law's integral state I_k (sum of the range errors), m; None for laws without one.
    """

    measured_planar_range_m: float | None = None
    control_range_m: float | None = None
    range_error_m: float | None = None
    aoa_rad: float | None = None
    theta_rad: float | None = None
    target_x_m: float | None = None
    target_y_m: float | None = None
    target_cov_m2: tuple[float, float, float] | None = None
    target_vx_m_s: float | None = None
    target_vy_m_s: float | None = None
    speed_cmd_m_s: float | None = None
    integral_speed_m_s: float | None = None
    integral_sum_m: float | None = None


NO_DIAGNOSTICS = ControllerDiagnostics()


@dataclass
class ControlCommand:
    """A control law's output, world NED. A None field is not controlled by the law (the core fills z).

    vx_m_s, vy_m_s: horizontal velocity, m/s; x_m, y_m: horizontal position, m (with a velocity: feed-forward);
    z_m: position down, m; yaw_rad: heading setpoint, rad; ``diagnostics``: what the law knows about the step
    (FollowerStatus's law fields; None: nothing).
    """

    vx_m_s: float | None = None
    vy_m_s: float | None = None
    x_m: float | None = None
    y_m: float | None = None
    z_m: float | None = None
    yaw_rad: float | None = None
    diagnostics: ControllerDiagnostics | None = None


@runtime_checkable
class Controller(Protocol):
    """A control law. Pure: no I/O, no clock (``now`` is an argument)."""

    name: str

    def reset(self) -> None:
        """Forgets the law's memory (integral, previous error, filters): called on hover, hold, pilot, start."""

    def on_measurement(self, m: MountedMeasurement, vehicle: VehicleState, now: float) -> ControlCommand | None:
        """One control step on a NEW valid measurement; None: no new command."""

    def on_tick(self, vehicle: VehicleState, now: float) -> ControlCommand | None:
        """Between samples (10 Hz tick); None: keep the last command."""

    def observe(self, m: MountedMeasurement, vehicle: VehicleState, now: float) -> None:
        """A NEW valid measurement while not following (take-off): update the estimators, command nothing,
        so the first follow command rests on a settled estimate."""
