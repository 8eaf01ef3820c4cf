"""Every Rerun entity path the viewer logs to, built from the vehicle name (one place, like schemas.keys).

3-D scene under ``world`` (NED: x north, y east, z down, m); time series under ``plots/<vehicle>/``;
text logs under ``log/<vehicle>/``.
"""

from __future__ import annotations

WORLD = "world"


class VehiclePaths:
    """The entity paths of one vehicle."""

    def __init__(self, vehicle: str) -> None:
        self.vehicle = vehicle
        w = f"{WORLD}/{vehicle}"
        p = f"plots/{vehicle}"
        lg = f"log/{vehicle}"
        self.world = w
        self.drone = f"{w}/drone"  # Transform3D: pose of body FRD in world NED
        self.drone_body = f"{w}/drone/body"  # Boxes3D (static, body frame)
        self.drone_heading = f"{w}/drone/heading"  # Arrows3D along body x (static, body frame)
        self.drone_trail = f"{w}/drone_trail"
        self.drone_truth = f"{w}/drone_truth"
        self.target_truth = f"{w}/target_truth"
        self.target_trail = f"{w}/target_trail"
        self.target_estimate = f"{w}/target_estimate"
        self.uwb_ray = f"{w}/uwb_ray"
        self.velocity_cmd = f"{w}/velocity_cmd"
        self.plots = p
        # one time-series view per root; its series below it
        self.range_root, (self.range_measured, self.range_planar, self.range_wanted) = _plot(p, "range", "measured_slant_m", "planar_m", "wanted_m")
        self.aoa_root, (self.aoa_measured, self.aoa_plus15, self.aoa_minus15) = _plot(p, "aoa", "measured_deg", "plus_15_deg", "minus_15_deg")
        self.height_root, (self.height_actual, self.height_wanted) = _plot(p, "height", "actual_m", "wanted_m")
        self.error_root, (self.error_x, self.error_y) = _plot(p, "error", "x_m", "y_m")
        self.speed_root, (self.speed_cmd,) = _plot(p, "speed", "cmd_m_s")
        self.log = lg
        self.log_follower = f"{lg}/follower"
        self.log_commands = f"{lg}/commands"
        self.log_events = f"{lg}/events"
        self.log_vehicle = f"{lg}/vehicle"


def _plot(plots: str, name: str, *series: str) -> tuple[str, tuple[str, ...]]:
    """The root of one plot under ``plots`` and the paths of its series."""
    root = f"{plots}/{name}"
    return root, tuple(f"{root}/{s}" for s in series)
