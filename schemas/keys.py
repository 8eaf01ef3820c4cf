"""Every key expression of the system, built from a vehicle name. No service spells a key by hand.

Per-vehicle keys: ``uwbf/<vehicle>/<topic>``. Global keys sit under the verbatim chunk ``@sim``, which
wildcards never match and no vehicle can be named: ``uwbf/@sim/clock``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from schemas.base import Message
from schemas.follower import FollowerControl, FollowerStatus
from schemas.sim import SimClock
from schemas.truth import TruthPose
from schemas.uwb import UwbMeasurement
from schemas.vehicle import VehicleCommand, VehicleEvent, VehicleSetpoint, VehicleState, VehicleVision

ROOT = "uwbf"
DEFAULT_VEHICLE = "uav1"
SIM_CLOCK = f"{ROOT}/@sim/clock"
ALL_VEHICLES = "*"

_NAME = re.compile(r"^[a-z0-9_-]+$")

# topic (the key below uwbf/<vehicle>/) -> the message type that travels on it
TOPIC_TYPES: dict[str, type[Message]] = {
    "uwb/measurement": UwbMeasurement,
    "vehicle/state": VehicleState,
    "vehicle/setpoint": VehicleSetpoint,
    "vehicle/command": VehicleCommand,
    "vehicle/event": VehicleEvent,
    "vehicle/vision": VehicleVision,
    "vehicle/sim_truth": TruthPose,  # simulation only: px4-gateway --sim-truth (PX4 SITL's ground truth)
    "truth/vehicle": TruthPose,
    "truth/target": TruthPose,
    "follower/status": FollowerStatus,
    "follower/control": FollowerControl,
}
GLOBAL_TYPES: dict[str, type[Message]] = {SIM_CLOCK: SimClock}


def validate_name(name: str, what: str = "vehicle") -> str:
    """Returns ``name`` if it is a valid key chunk (``[a-z0-9_-]+``), else raises ValueError."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"invalid {what} name {name!r}: use lower-case letters, digits, '_' and '-'")
    return name


def vehicle_key(vehicle: str, topic: str) -> str:
    """``uwbf/<vehicle>/<topic>``; ``vehicle`` may be ``*`` to match every vehicle."""
    if vehicle != ALL_VEHICLES:
        validate_name(vehicle)
    if topic not in TOPIC_TYPES:
        raise KeyError(f"unknown topic {topic!r}; known: {', '.join(sorted(TOPIC_TYPES))}")
    return f"{ROOT}/{vehicle}/{topic}"


def _service_key(vehicle: str, kind: str, service: str) -> str:
    if vehicle != ALL_VEHICLES:
        validate_name(vehicle)
    if service != "*":
        validate_name(service, "service")
    return f"{ROOT}/{vehicle}/{kind}/{service}"


def alive_key(vehicle: str, service: str) -> str:
    """Liveliness token of one service instance: ``uwbf/<vehicle>/alive/<service>``."""
    return _service_key(vehicle, "alive", service)


ALL_ALIVE = f"{ROOT}/*/alive/*"


def health_key(vehicle: str, service: str) -> str:
    """Health queryable of one service instance: ``uwbf/<vehicle>/health/<service>`` (JSON replies)."""
    return _service_key(vehicle, "health", service)


ALL_HEALTH = f"{ROOT}/*/health/*"


def _topic_key(topic: str) -> property:
    """A VehicleKeys attribute: the key of ``topic`` for that vehicle."""
    return property(lambda keys: keys.topic(topic), doc=f"uwbf/<vehicle>/{topic}")


@dataclass(frozen=True)
class VehicleKeys:
    """All keys of one vehicle: ``keys.topic("uwb/measurement")``, or as attributes (``keys.uwb_measurement``)."""

    vehicle: str

    def __post_init__(self) -> None:
        if self.vehicle != ALL_VEHICLES:
            validate_name(self.vehicle)

    def topic(self, topic: str) -> str:
        return vehicle_key(self.vehicle, topic)

    def alive(self, service: str) -> str:
        return alive_key(self.vehicle, service)

    def health(self, service: str) -> str:
        return health_key(self.vehicle, service)


# one attribute per topic: keys.uwb_measurement, keys.vehicle_state, ... (the topic with "_" for "/")
for _topic in TOPIC_TYPES:
    setattr(VehicleKeys, _topic.replace("/", "_"), _topic_key(_topic))
del _topic


@dataclass(frozen=True)
class ParsedKey:
    vehicle: str | None  # None for global keys
    topic: str  # e.g. "uwb/measurement", "alive/follower", or the whole key for global ones


def parse_key(key: str) -> ParsedKey:
    """Splits a concrete key into vehicle and topic; raises ValueError for keys outside the system."""
    key = str(key)
    if key in GLOBAL_TYPES:
        return ParsedKey(None, key)
    parts = key.split("/", 2)
    if len(parts) != 3 or parts[0] != ROOT:
        raise ValueError(f"key {key!r} is not a uwb-follow key (uwbf/<vehicle>/<topic>)")
    validate_name(parts[1])
    return ParsedKey(parts[1], parts[2])


def type_for_key(key: str) -> type[Message] | None:
    """The message type that travels on a concrete key, or None if the key carries no typed sample."""
    key = str(key)
    if key in GLOBAL_TYPES:
        return GLOBAL_TYPES[key]
    try:
        parsed = parse_key(key)
    except ValueError:
        return None
    return TOPIC_TYPES.get(parsed.topic)
