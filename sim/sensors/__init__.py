"""UWB sensor models (gaussian, firmware, measured) and ``build_uwb_sensor``.

``build_uwb_sensor(cfg, rng)`` takes the scenario's ``[sensor]`` table (``model`` plus its parameters) and
returns a ``UwbSensor``: ``measure(t, block, antenna_pos_ned, body_q, target_pos_ned, tag_yaw_rad)`` ->
``UwbMeasurement`` (status "ok" or "err") or None (dropout). Slant range always; AoA in the antenna frame.
The caller paces the 10 Hz blocks and owns the seed (``rng``). A bad cfg raises ValueError naming the key.
"""

from __future__ import annotations

import importlib
from typing import Any, Protocol, runtime_checkable

import numpy as np

from schemas.uwb import UwbMeasurement

MODELS: dict[str, str] = {
    "gaussian": "sim.sensors.gaussian:GaussianSensor",
    "firmware": "sim.sensors.firmware:FirmwareSensor",
    "measured": "sim.sensors.measured:MeasuredSensor",
}


@runtime_checkable
class UwbSensor(Protocol):
    model: str

    def measure(self, t: float, block: int, antenna_pos_ned, body_q, target_pos_ned, tag_yaw_rad: float | None = None) -> UwbMeasurement | None:
        """One ranging block at ``t`` (s); None is a dropout."""
        ...

    def reset(self) -> None: ...


def build_uwb_sensor(cfg: dict[str, Any], rng: np.random.Generator | None = None) -> UwbSensor:
    """The sensor described by ``cfg`` (``model`` defaults to "gaussian")."""
    cfg = dict(cfg or {})
    model = cfg.get("model", "gaussian")
    if model not in MODELS:
        raise ValueError(f"sensor.model: unknown model {model!r} (known: {', '.join(MODELS)})")
    module_name, cls_name = MODELS[model].split(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    return cls(cfg, rng if rng is not None else np.random.default_rng(0))


__all__ = ["MODELS", "UwbSensor", "build_uwb_sensor"]
