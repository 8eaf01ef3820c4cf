"""Control laws of the follower and their registry: ``make_controller(name, config)``."""

from __future__ import annotations

import importlib

from services.follower.config import FollowerConfig
from services.follower.controllers.base import ControlCommand, Controller, MountedMeasurement

# name -> "module:class"; imported only when asked for (uwbf.py belongs to the tracker issue)
CONTROLLERS: dict[str, str] = {
    "paper": "services.follower.controllers.paper:PaperController",
    "uwbf": "services.follower.controllers.uwbf:UwbfController",
}


def make_controller(name: str, config: FollowerConfig) -> Controller:
    """The control law ``name`` built for ``config``; ValueError for an unknown name."""
    target = CONTROLLERS.get(name)
    if target is None:
        raise ValueError(f"unknown controller {name!r}: choose one of {', '.join(sorted(CONTROLLERS))}")
    module_name, cls_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            raise ValueError(f"controller {name!r} is not available ({module_name} is missing)") from None
        raise
    return getattr(module, cls_name)(config)


__all__ = ["CONTROLLERS", "ControlCommand", "Controller", "MountedMeasurement", "make_controller"]
