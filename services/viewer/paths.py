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
        self.range_root = f"{p}/range"
        self.range_measured = f"{p}/range/measured_slant_m"
        self.range_planar = f"{p}/range/planar_m"
        self.range_wanted = f"{p}/range/wanted_m"
        self.aoa_root = f"{p}/aoa"
        self.aoa_measured = f"{p}/aoa/measured_deg"
        self.aoa_plus15 = f"{p}/aoa/plus_15_deg"
        self.aoa_minus15 = f"{p}/aoa/minus_15_deg"
        self.height_root = f"{p}/height"
        self.height_actual = f"{p}/height/actual_m"
        self.height_wanted = f"{p}/height/wanted_m"
        self.error_root = f"{p}/error"
        self.error_x = f"{p}/error/x_m"
        self.error_y = f"{p}/error/y_m"
        self.speed_root = f"{p}/speed"
        self.speed_cmd = f"{p}/speed/cmd_m_s"
        self.log = lg
        self.log_follower = f"{lg}/follower"
        self.log_commands = f"{lg}/commands"
        self.log_events = f"{lg}/events"
        self.log_vehicle = f"{lg}/vehicle"
