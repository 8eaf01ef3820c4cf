"""Which samples the viewer logs: each fast stream decimated to a display rate by its own stamps (pure).

A person reads a 3-D pose or a plot at 10-20 Hz; the bus carries vehicle state and truth at 50-100 Hz. A stream
whose expected rate (``rates.EXPECTED_HZ``) is above the display rate is cut into slots of one display period of
*sample time*: the first sample whose stamp falls in a slot newer than the last logged one is logged, the rest
of that slot are not. The choice depends on the stamps only, so a simulation at ``--speed 5`` logs the samples
it logs at 1x, and a replay logs the same samples every time. Streams at or below the display rate (UWB and the
follower's status at 10 Hz) and event topics are logged whole. A stamp more than ``RESTART_S`` behind the last
logged one starts the stream's slots again (a restarted simulation, a replay from the start).

The last sample not logged is kept per key (``pending``) so that the caller can log it when the stream pauses or
the viewer stops: the recording ends where the flight ended.
"""

from __future__ import annotations

import math
from typing import Generic, Iterable, TypeVar

from services.viewer.rates import EXPECTED_HZ

DEFAULT_DISPLAY_HZ = 10.0  # the viewer's display rate: a pose or a plot reads well at 10 Hz
RESTART_S = 1.0  # a stamp this far behind the last logged one starts the key's slots again
SLOT_EPS = 1e-3  # of a slot: a stamp this close below a slot's start counts in that slot (float rounding of k * dt)

T = TypeVar("T")


def display_period_s(topic: str, display_hz: float) -> float:
    """Sample time per logged sample of ``topic`` (0.0: every sample is logged)."""
    expected = EXPECTED_HZ.get(topic)
    if display_hz <= 0.0 or expected is None or expected <= display_hz:
        return 0.0
    return 1.0 / display_hz


def slot(stamp: float, period_s: float) -> int:
    """The display slot a stamp falls in (slots of ``period_s`` from stamp 0)."""
    return math.floor(stamp / period_s + SLOT_EPS)


class Decimator(Generic[T]):
    """``offer(key, topic, stamp, item)`` -> True when the sample is to be logged now.

    A sample not logged becomes the key's ``pending`` item (replacing an older one); ``take_pending(key)`` hands
    it over (and counts it as logged, so its slot is not logged twice).
    """

    def __init__(self, display_hz: float) -> None:
        if not display_hz >= 0.0:
            raise ValueError(f"display rate must be >= 0 Hz (0: every sample), not {display_hz!r}")
        self.display_hz = display_hz
        self._period: dict[str, float] = {}  # key -> display period, s (0: all)
        self._last_slot: dict[str, int] = {}
        self._last_stamp: dict[str, float] = {}
        self.pending: dict[str, tuple[float, T]] = {}  # key -> (stamp, item) of the newest sample not logged
        self.decimated = 0  # samples not logged (some of them later logged as pending)

    def _period_of(self, key: str, topic: str) -> float:
        p = self._period.get(key)
        if p is None:
            p = self._period[key] = display_period_s(topic, self.display_hz)
        return p

    def offer(self, key: str, topic: str, stamp: float, item: T) -> bool:
        period = self._period_of(key, topic)
        if period == 0.0:
            return True
        s = slot(stamp, period)
        last = self._last_slot.get(key)
        if last is None or s > last or self._last_stamp[key] - stamp > RESTART_S:
            self._last_slot[key] = s
            self._last_stamp[key] = stamp
            self.pending.pop(key, None)
            return True
        if stamp >= self._last_stamp[key]:
            self.pending[key] = (stamp, item)
        self.decimated += 1
        return False

    def take_pending(self, key: str) -> T | None:
        """The key's newest sample not logged (None if there is none); from now on it counts as logged."""
        got = self.pending.pop(key, None)
        if got is None:
            return None
        stamp, item = got
        self._last_stamp[key] = stamp
        return item

    def take_all_pending(self) -> list[T]:
        """Every key's pending sample, oldest stamp first (what the recording needs before it closes)."""
        keys = sorted(self.pending, key=lambda k: self.pending[k][0])
        return [item for k in keys if (item := self.take_pending(k)) is not None]


def logged_indices(stamps: Iterable[float], topic: str, display_hz: float) -> list[int]:
    """Indices of the samples of one key the viewer logs, the final sample included (the rule, on a list)."""
    d: Decimator[int] = Decimator(display_hz)
    out = [i for i, stamp in enumerate(stamps) if d.offer("key", topic, stamp, i)]
    out += d.take_all_pending()
    return out
