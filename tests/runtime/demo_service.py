"""A minimal service built on the runtime, for the runtime's own tests (publishes follower/status at 20 Hz)."""

import sys

from schemas import FollowerStatus
from services.runtime import CommonSettings, load_settings, run_service


class DemoSettings(CommonSettings, kw_only=True):
    rate_hz: float = 20.0


def body(ctx):
    pub = ctx.bus.publisher("follower/status")
    seen = ctx.bus.queue("uwb/measurement")
    for now in ctx.periodic(1.0 / ctx.settings.rate_hz):
        got = seen.drain()
        ctx.health["measurements"] = ctx.health.get("measurements", 0) + len(got)
        pub.put(FollowerStatus(stamp=now, mode="idle", reason=f"{ctx.health['measurements']} measurements"))


if __name__ == "__main__":
    settings, _ = load_settings(DemoSettings, "demo", sys.argv[1:])
    sys.exit(run_service("demo", settings, body))
