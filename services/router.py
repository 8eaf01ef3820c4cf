"""`uwbf router`: a Zenoh router in Python (for hosts without zenohd). Services connect to it as clients."""

from __future__ import annotations

import os
import signal
import threading

from services.runtime.config import CommonSettings, SettingsError, load_settings
from services.runtime.logs import get_logger, setup_logging
from services.runtime.session import open_session


class RouterSettings(CommonSettings, kw_only=True):
    """A Zenoh router; --listen ENDPOINT (default tcp/127.0.0.1:7447), --connect other routers."""


def main(argv: list[str] | None = None) -> int:
    settings, _ = load_settings(RouterSettings, "router", argv)
    setup_logging(settings.log_level)
    log = get_logger("router")
    stop = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())
    try:
        session = open_session(settings, mode="router")
    except SettingsError as exc:
        log.error("%s", exc)
        return 2
    except Exception as exc:
        log.error("cannot start the router on %s: %s", settings.listen or "tcp/127.0.0.1:7447", exc)
        return 1
    try:
        where = ", ".join(settings.listen) or (f"the endpoints of {settings.zenoh_config or os.environ.get('ZENOH_CONFIG')}" if (settings.zenoh_config or os.environ.get("ZENOH_CONFIG")) else "tcp/127.0.0.1:7447")
        log.info("router %s listening on %s", session.zid(), where)
        while not stop.wait(0.2):
            pass
    finally:
        session.close()
    log.info("router stopped")
    return 0
