"""The simulated PX4 multicopter (pure numpy/Python): VehicleModel, VehicleParams, CommandOutcome.

See docs/contracts.md ("Simulated world parts") and sim/vehicle/model.py (commander.py, dynamics.py, estimate.py).
"""

from sim.vehicle.bench import bench_steps_per_s, bench_summary
from sim.vehicle.model import CommandOutcome, VehicleModel
from sim.vehicle.params import VehicleParams, default_px4_params

__all__ = [
    "CommandOutcome",
    "VehicleModel",
    "VehicleParams",
    "bench_steps_per_s",
    "bench_summary",
    "default_px4_params",
]
