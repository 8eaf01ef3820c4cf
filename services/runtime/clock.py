"""Clocks: the time base of a deployment. Services take `now` from here and nowhere else.

WallClock: UTC wall-clock seconds (hardware; hosts kept in sync with chrony/NTP).
SimClockFollower: the simulation time published on uwbf/@sim/clock, so a simulation can run faster than
real time; sleeps wait for the simulated time to advance, not for wall time.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Current time (s) on this clock."""

    def wait_until(self, t: float, stop: threading.Event) -> bool:
        """Blocks until the clock reaches ``t`` or ``stop`` is set; returns False when stopped."""

    def ready(self) -> bool:
        """True once the clock has a time (a sim clock before its first tick has none)."""


class WallClock:
    def now(self) -> float:
        return time.time()

    def ready(self) -> bool:
        return True

    def wait_until(self, t: float, stop: threading.Event) -> bool:
        while not stop.is_set():
            dt = t - time.time()
            if dt <= 0:
                return True
            stop.wait(min(dt, 0.2))
        return False


class SimClockFollower:
    """Follows the simulation clock. ``update`` is fed by a subscriber on uwbf/@sim/clock."""

    def __init__(self) -> None:
        self._t: float | None = None
        self._running = True
        self._cond = threading.Condition()

    def update(self, t: float, running: bool = True) -> None:
        with self._cond:
            if self._t is None or t >= self._t:
                self._t = t
            self._running = running
            self._cond.notify_all()

    def ready(self) -> bool:
        return self._t is not None

    @property
    def running(self) -> bool:
        return self._running

    def now(self) -> float:
        return 0.0 if self._t is None else self._t

    def wait_until(self, t: float, stop: threading.Event) -> bool:
        with self._cond:
            while not stop.is_set():
                if self._t is not None and self._t >= t:
                    return True
                self._cond.wait(0.1)
        return False

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()
