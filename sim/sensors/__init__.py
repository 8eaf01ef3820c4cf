"""UWB sensor models (gaussian, firmware, measured) and ``build_uwb_sensor``.

``build_uwb_sensor(cfg, rng)`` takes the scenario's ``[sensor]`` table (``model`` plus its parameters) and
returns a ``UwbSensor``: ``measure(t, block, antenna_pos_ned, body_q, target_pos_ned, tag_yaw_rad)`` ->
``UwbMeasurement`` (status "ok" or "err") or None (dropout). Slant range always; AoA in the antenna frame.
The caller paces the 10 Hz blocks and owns the seed (``rng``). A bad cfg raises ValueError naming the key.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from schemas.uwb import UwbMeasurement
from services.registry import Registry

# model -> "module:class"; imported when used. Every class has ``from_cfg(cfg, rng)`` and ``MODEL_KEYS``
# (sim/sensors/base.py) and answers the UwbSensor protocol.
MODELS = Registry(
    "sensor.model",
    {
        "gaussian": "sim.sensors.gaussian:GaussianSensor",
        "firmware": "sim.sensors.firmware:FirmwareSensor",
        "measured": "sim.sensors.measured:MeasuredSensor",
    },
)


@runtime_checkable
class UwbSensor(Protocol):
    model: str

    def measure(self, t: float, block: int, antenna_pos_ned, body_q, target_pos_ned, tag_yaw_rad: float | None = None) -> UwbMeasurement | None:
        """One ranging block at ``t`` (s); None is a dropout."""
        ...

    def reset(self) -> None: ...


def other_models_keys(model: str) -> set[str]:
    """The cfg keys only the other registered models read (a table may carry them: `--sensor MODEL` swaps
    the model of a scenario's table, whose other keys are then ignored)."""
    own = set(MODELS.load(model).MODEL_KEYS)
    return {k for name in MODELS if name != model for k in MODELS.load(name).MODEL_KEYS} - own


def build_uwb_sensor(cfg: dict[str, Any], rng: np.random.Generator | None = None) -> UwbSensor:
    """The sensor described by ``cfg`` (``model`` defaults to "gaussian"); ValueError naming a bad key."""
    cfg = dict(cfg or {})
    model = cfg.get("model", "gaussian")
    cls = MODELS.load(model)
    foreign = other_models_keys(model)
    sensor = cls.from_cfg({k: v for k, v in cfg.items() if k not in foreign}, rng if rng is not None else np.random.default_rng(0))
    sensor.ignored_keys = sorted(k for k in cfg if k in foreign)
    return sensor


__all__ = ["MODELS", "UwbSensor", "build_uwb_sensor", "other_models_keys"]
