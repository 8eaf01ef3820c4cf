"""Control laws of the follower and their registry: ``make_controller(name, config)``.

CONTROLLERS maps a name to the law's class; the class is called with the FollowerConfig and must satisfy the
Controller protocol (controllers/base.py). Adding a law: docs/contracts.md, "Adding a controller".
"""

from __future__ import annotations

from services.follower.config import FollowerConfig
from services.follower.controllers.base import ControlCommand, Controller, MountedMeasurement
from services.registry import Registry

CONTROLLERS = Registry(
    "controller",
    {
        "paper": "services.follower.controllers.paper:PaperController",
        "uwbf": "services.follower.controllers.uwbf:UwbfController",
    },
)


def make_controller(name: str, config: FollowerConfig) -> Controller:
    """The control law ``name`` built for ``config``; ValueError naming the choices for an unknown name."""
    return CONTROLLERS.load(name)(config)


def load_calibration(path: str | None):
    """The UWB calibration written by `uwbf uwb characterize` (services.uwb_driver.calibration.Calibration), or
    None without a path; CalibrationError (a ValueError) names the file."""
    if not path:
        return None
    from services.uwb_driver.calibration import Calibration

    return Calibration.load(path)


__all__ = ["CONTROLLERS", "ControlCommand", "Controller", "MountedMeasurement", "load_calibration", "make_controller"]
