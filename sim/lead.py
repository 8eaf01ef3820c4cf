"""The world's bounded lead over a follower: the follower's liveliness and how far its time has got.

sim-world (bus level and external vehicle) holds its next step while a *known* follower's newest
follower/status or vehicle/setpoint stamp is more than ``max_lead_s`` behind it (sim/world_service.py tells
the whole rule). Thread-safe: Zenoh callbacks feed it, the world's loop asks it.
"""

from __future__ import annotations

import threading
import time


class FollowerWatch:
    """Liveliness of the follower and how far its time has got (thread-safe).

    The follower is *known* once its token is held and a sample of it arrived since the token appeared; only
    a known follower bounds the world (a joining one is not waited for: it takes up the current clock). Any
    change of the token (gone, back) forgets the follower's time: a returning follower is a new one.

    The follower's time is the newest stamp of its follower/status or vehicle/setpoint samples (two streams,
    so that one dropped sample does not stall the world). If nothing new arrives for ``nudge_s`` of wall time
    while the world waits, the bound moves on by one follower tick (``tick_s``), as if the sample were lost
    (the follower cannot tick again until the clock passes its next tick time); a new stamp resets that.
    """

    def __init__(self, tick_s: float = 0.1, nudge_s: float = 0.25) -> None:
        self.cond = threading.Condition()
        self.alive = False
        self.last_stamp: float | None = None
        self.extra_s = 0.0
        self.tick_s = tick_s
        self.nudge_s = nudge_s
        self.nudges = 0
        self.joins = 0  # token appearances (a follower started, or came back after a bus outage)
        self.leaves = 0

    def on_token(self, sample) -> None:
        import zenoh

        self.set_alive(sample.kind == zenoh.SampleKind.PUT)

    def set_alive(self, alive: bool) -> None:
        with self.cond:
            if alive and not self.alive:
                self.joins += 1
            elif self.alive and not alive:
                self.leaves += 1
            self.alive = alive
            self.last_stamp = None  # a new (or no) follower: its time so far says nothing
            self.extra_s = 0.0
            self.cond.notify_all()

    def on_stamp(self, rec) -> None:
        with self.cond:
            if self.last_stamp is None or rec.msg.stamp > self.last_stamp:
                self.last_stamp = rec.msg.stamp
                self.extra_s = 0.0
            self.cond.notify_all()

    @property
    def known(self) -> bool:
        """Alive and heard from since its token appeared: the follower that bounds the world's lead."""
        return self.alive and self.last_stamp is not None

    def allows(self, t_next: float, max_lead_s: float) -> bool:
        """True if the world may step to ``t_next`` now (no known follower, or within the bound)."""
        if not self.known:
            return True
        return t_next <= self.last_stamp + max_lead_s + self.extra_s + 1e-9

    def wait_lead(self, t_next: float, max_lead_s: float, timeout_s: float, stop: threading.Event,
                  heartbeat=None, heartbeat_s: float = 0.1) -> bool:
        """Blocks while a known follower's time is more than ``max_lead_s`` behind ``t_next``. Returns False if
        it gave up after ``timeout_s`` of wall time without any progress of the follower. ``heartbeat()`` is
        called every ``heartbeat_s`` of wall time meanwhile (outside the lock: it republishes the clock)."""
        now = time.monotonic()
        deadline = now + timeout_s
        nudge_at = now + (self.nudge_s if self.nudge_s > 0 else timeout_s)
        beat_at = now + heartbeat_s
        while True:
            with self.cond:
                while not stop.is_set() and not self.allows(t_next, max_lead_s):
                    now = time.monotonic()
                    if now >= deadline:
                        return False
                    if heartbeat is not None and now >= beat_at:
                        break
                    if self.nudge_s > 0 and now >= nudge_at and self.last_stamp is not None:
                        self.extra_s += self.tick_s
                        self.nudges += 1
                        nudge_at = now + (self.nudge_s if self.nudge_s > 0 else timeout_s)
                        continue
                    wake = min(deadline, nudge_at, beat_at if heartbeat is not None else deadline)
                    self.cond.wait(max(0.0, wake - now))
                else:
                    return True
            heartbeat()
            beat_at = time.monotonic() + heartbeat_s
