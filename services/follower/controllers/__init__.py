"""Control laws of the follower and their registry: ``make_controller(name, config)``.

CONTROLLERS maps a name to the law's class; the class is called with the FollowerConfig and must satisfy the
Controller protocol (controllers/base.py). Adding a law: docs/contracts.md, "Adding a controller".
"""

from __future__ import annotations

from dataclasses import MISSING, fields
from typing import Any, TypeVar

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


P = TypeVar("P")


def law_params(cls: type[P], config: FollowerConfig) -> P:
    """A law's parameter dataclass filled from the FollowerConfig fields of the same names: a field without a
    default takes the config's value as it is; a field with a default takes the config's value when it is set
    (not null), else the default, converted to the default's type."""
    vals: dict[str, Any] = {}
    for f in fields(cls):  # type: ignore[arg-type]
        v = getattr(config, f.name, None)
        if f.default is MISSING:
            if not hasattr(config, f.name):
                raise ValueError(f"{cls.__name__}: the follower config has no field `{f.name}`")
            vals[f.name] = v
        else:
            vals[f.name] = type(f.default)(f.default if v is None else v)
    return cls(**vals)


def load_calibration(path: str | None):
    """The UWB calibration written by `uwbf uwb characterize` (services.uwb_driver.calibration.Calibration), or
    None without a path; CalibrationError (a ValueError) names the file."""
    if not path:
        return None
    from services.uwb_driver.calibration import Calibration

    return Calibration.load(path)


__all__ = ["CONTROLLERS", "ControlCommand", "Controller", "MountedMeasurement", "law_params", "load_calibration", "make_controller"]
