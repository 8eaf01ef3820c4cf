"""uwbf/@sim/clock: the simulation's time (100 Hz), which every service follows in the bus-level sim."""

from __future__ import annotations

from typing import Annotated

import msgspec

from schemas.base import Message


class SimClock(Message, frozen=True, kw_only=True):
    """Simulation time. ``stamp`` is the simulation time itself (s since the scenario's start)."""

    TYPE_NAME = "SimClock"
    VERSION = 1

    speed: Annotated[float, msgspec.Meta(ge=0.0, le=100000.0, description="target speed-up over real time")] = 1.0
    running: Annotated[bool, msgspec.Meta(description="false once the scenario has ended")] = True
