"""The runtime shared by every service: settings, Zenoh session, typed pub/sub, clock, liveliness, shutdown.

A service is a thin shell::

    class Settings(CommonSettings, kw_only=True):
        rate_hz: float = 10.0

    def main(argv=None) -> int:
        settings = load_settings(Settings, "my-service", argv)
        return run_service("my-service", settings, body)

    def body(ctx: ServiceContext) -> None:
        pub = ctx.bus.publisher("follower/status")
        for now in ctx.periodic(0.1):      # ends when SIGINT/SIGTERM arrives
            pub.put(FollowerStatus(stamp=now, mode="idle"))
"""

from services.runtime.bus import Bus, Latest, Publisher, Queue
from services.runtime.clock import Clock, SimClockFollower, WallClock
from services.runtime.config import CommonSettings, FieldValueError, SettingsError, load_settings
from services.runtime.logs import RateLimitedLog, get_logger
from services.runtime.service import AlreadyRunning, ServiceContext, run_service, stop_on_signals
from services.runtime.session import open_session, zenoh_config

__all__ = [
    "AlreadyRunning",
    "Bus",
    "Clock",
    "CommonSettings",
    "FieldValueError",
    "Latest",
    "Publisher",
    "Queue",
    "RateLimitedLog",
    "ServiceContext",
    "SettingsError",
    "SimClockFollower",
    "WallClock",
    "get_logger",
    "load_settings",
    "open_session",
    "run_service",
    "stop_on_signals",
    "zenoh_config",
]
