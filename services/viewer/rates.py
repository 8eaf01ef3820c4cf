"""The viewer logs at the rates it expects, not at whatever arrives (pure: times come as arguments).

Each key has an expected rate (the README's key table). A sample is admitted when the key's wall-clock cap is
not spent (a token bucket of ``expected_hz * headroom * max_speed`` samples per second: a simulation at
``--speed 5`` fits, a flood does not) and either

1. its own stamp is at least half an expected period after the last admitted sample of that key (new data, at
   whatever speed the simulation runs), or
2. the key's slack is not spent: a bucket of ``expected_hz * headroom`` per wall second for samples whose stamp
   does not move on (repeats, stale samples, a replay from the start). A flood of stale samples is held to
   about the expected rate instead of being logged whole.

Event topics (commands, events, operator requests) have the cap only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# topic -> expected rate, Hz (None: on event)
EXPECTED_HZ: dict[str, float | None] = {
    "uwb/measurement": 10.0,
    "vehicle/state": 50.0,
    "vehicle/vision": 50.0,
    "vehicle/setpoint": 10.0,
    "truth/vehicle": 100.0,
    "truth/target": 100.0,
    "vehicle/sim_truth": 50.0,  # px4-gateway --sim-truth (PX4 SITL only), at the gateway state rate
    "follower/status": 10.0,
    "vehicle/event": None,
    "vehicle/command": None,
    "follower/control": None,
}
EVENT_CAP_HZ = 20.0  # events and commands per key and wall second, times max_speed


class _Bucket:
    """Tokens refilled at ``rate_hz`` up to one second's worth; starts full."""

    __slots__ = ("rate_hz", "tokens", "last")

    def __init__(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self.tokens = max(rate_hz, 1.0)
        self.last: float | None = None

    def refill(self, now: float) -> None:
        if self.last is not None and now > self.last:
            self.tokens = min(max(self.rate_hz, 1.0), self.tokens + (now - self.last) * self.rate_hz)
        self.last = now

    def take(self) -> bool:
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


@dataclass
class _KeyGate:
    min_dt_s: float  # sample time between new samples (0: events)
    cap: _Bucket
    slack: _Bucket | None
    last_stamp: float | None = None


@dataclass
class RateGate:
    """``admit(key, topic, stamp, wall_s)`` -> bool; counts what it held back per topic in ``dropped``."""

    max_speed: float = 20.0  # simulation speed-up the wall-clock cap allows for
    headroom: float = 2.0  # admitted up to this many times the expected rate
    _keys: dict[str, _KeyGate] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)

    def _gate(self, key: str, topic: str) -> _KeyGate:
        g = self._keys.get(key)
        if g is None:
            hz = EXPECTED_HZ.get(topic)
            if hz is None:
                g = _KeyGate(0.0, _Bucket(EVENT_CAP_HZ * self.max_speed), None)
            else:
                g = _KeyGate(1.0 / (hz * self.headroom), _Bucket(hz * self.headroom * self.max_speed), _Bucket(hz * self.headroom))
            self._keys[key] = g
        return g

    def admit(self, key: str, topic: str, stamp: float, wall_s: float) -> bool:
        g = self._gate(key, topic)
        g.cap.refill(wall_s)
        ok = g.cap.tokens >= 1.0
        if ok and g.slack is not None:
            g.slack.refill(wall_s)
            new = g.last_stamp is None or stamp - g.last_stamp >= g.min_dt_s
            ok = new or g.slack.take()
        if not ok:
            self.dropped[topic] = self.dropped.get(topic, 0) + 1
            return False
        g.cap.take()
        # a stamp that went back by more than a second starts the key's sample clock again (a restarted
        # simulation, a replay from the start); the cap still bounds what such a stream can log
        if g.last_stamp is None or stamp > g.last_stamp or g.last_stamp - stamp > 1.0:
            g.last_stamp = stamp
        return True
