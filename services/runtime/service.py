"""The life of a service: session, liveliness claim, clock, health queryable, signals, clean shutdown.

``run_service(name, settings, body)`` opens the session, refuses to start when the same service already runs
for the vehicle (two followers must never drive one drone), declares ``uwbf/<vehicle>/alive/<name>``, answers
health queries on ``uwbf/<vehicle>/health/<name>``, runs ``body(ctx)`` until SIGINT/SIGTERM, then closes
everything and returns 0. The body must return soon after ``ctx.stop`` is set.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

import zenoh

from schemas.keys import SIM_CLOCK, VehicleKeys, alive_key, health_key
from schemas.sim import SimClock
from services.runtime.bus import Bus, undeclare_quietly
from services.runtime.clock import Clock, SimClockFollower, WallClock
from services.runtime.config import CommonSettings, SettingsError
from services.runtime.logs import get_logger, setup_logging
from services.runtime.session import open_session_retrying


class AlreadyRunning(RuntimeError):
    """Another instance of the same service for the same vehicle holds the liveliness token."""


def claim_liveliness(session: zenoh.Session, key: str, timeout_s: float = 0.6) -> zenoh.LivelinessToken:
    """Declares the token ``key`` unless somebody already holds it (then raises AlreadyRunning)."""
    replies = session.liveliness().get(key, timeout=timeout_s)
    for reply in replies:
        try:
            if reply.ok is not None:
                raise AlreadyRunning(f"{key} is already held by a running instance")
        except AttributeError:  # pragma: no cover - older API
            raise AlreadyRunning(f"{key} is already held by a running instance") from None
    return session.liveliness().declare_token(key)


@dataclass
class ServiceContext:
    name: str
    settings: Any
    session: zenoh.Session
    bus: Bus
    clock: Clock
    stop: threading.Event
    log: Any
    health: dict = field(default_factory=dict)  # service-specific health, shown by `uwbf status`

    @property
    def keys(self) -> VehicleKeys:
        return self.bus.keys

    def now(self) -> float:
        return self.clock.now()

    def sleep(self, seconds: float) -> bool:
        """Sleeps on the service's clock; False if stopped meanwhile."""
        return self.clock.wait_until(self.clock.now() + seconds, self.stop)

    def wait_clock(self) -> bool:
        """Waits until the clock has a time (the first sim-clock tick); False if stopped."""
        while not self.clock.ready():
            if self.stop.wait(0.05):
                return False
        return True

    def periodic(self, period_s: float) -> Iterator[float]:
        """Yields the clock's time every ``period_s`` until stopped; late ticks are skipped, not bunched."""
        if not self.wait_clock():
            return
        nxt = self.clock.now()
        while not self.stop.is_set():
            if not self.clock.wait_until(nxt, self.stop):
                return
            now = self.clock.now()
            yield now
            nxt += period_s
            if now - nxt > period_s:  # fell behind (or the sim clock jumped): resynchronise
                nxt = now + period_s


def stop_on_signals() -> tuple[threading.Event, Callable[[], None]]:
    """For a service that prepares before run_service (opens sinks, prints a link): SIGINT / SIGTERM set the
    returned event from now on instead of killing the process. Returns (event, restore the old handlers)."""
    stop = threading.Event()
    old = {s: signal.signal(s, lambda _signum, _frame: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for s, h in old.items():
            signal.signal(s, h)
    return stop, restore


def run_service(name: str, settings: CommonSettings, body: Callable[[ServiceContext], None], claim: bool = True,
                stop: threading.Event | None = None) -> int:
    """Runs one service to completion; returns the process exit status. ``stop``: an event the caller already set
    from its own SIGINT / SIGTERM handler while it prepared (stop_on_signals), so that a signal that came before
    this call still ends the service cleanly (status 0)."""
    setup_logging(settings.log_level)
    log = get_logger(name)
    stop = threading.Event() if stop is None else stop

    def on_signal(signum, _frame):
        log.info("%s received, stopping", signal.Signals(signum).name)
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            session = open_session_retrying(settings, stop, log)
        except SettingsError as exc:
            log.error("%s", exc)
            return 2
        if session is None:  # stopped before a router was reachable
            log.info("stopped before connecting")
            return 0
        try:
            token = None
            if claim:
                try:
                    token = claim_liveliness(session, alive_key(settings.vehicle, name))
                except AlreadyRunning:
                    log.error("another %s is already running for vehicle %r; refusing to start (two %s instances must never drive one vehicle)", name, settings.vehicle, name)
                    return 3
            bus = Bus(session, settings.vehicle, settings.encoding, log)
            clock: Clock
            if settings.clock == "sim":
                follower = SimClockFollower()
                bus.subscribe(SIM_CLOCK, lambda r: follower.update(r.msg.stamp, r.msg.running), SimClock)
                clock = follower
            else:
                clock = WallClock()
            ctx = ServiceContext(name=name, settings=settings, session=session, bus=bus, clock=clock, stop=stop, log=log)
            started = time.time()

            def on_health(query: zenoh.Query) -> None:
                report = {"service": name, "vehicle": settings.vehicle, "uptime_s": round(time.time() - started, 3),
                          "clock": settings.clock, "clock_ready": clock.ready()}  # `uwbf control` tells "no clock yet" by it
                report.update(bus.stats.as_dict())
                report.update(ctx.health)
                query.reply(health_key(settings.vehicle, name), json.dumps(report, default=str))

            queryable = session.declare_queryable(health_key(settings.vehicle, name), on_health)
            log.info("started (vehicle %s, clock %s)", settings.vehicle, settings.clock)
            try:
                body(ctx)
            except KeyboardInterrupt:
                pass
            finally:
                stop.set()
                if isinstance(clock, SimClockFollower):
                    clock.wake()
                undeclare_quietly(queryable)
                bus.close()
                if token is not None:
                    undeclare_quietly(token)
            log.info("stopped")
            return 0
        finally:
            session.close()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
