"""Logging to stderr, and warnings limited in rate (bad input must be visible but never flood the log)."""

from __future__ import annotations

import logging
import sys
import threading
import time

_CONFIGURED = False


def setup_logging(level: str = "info") -> None:
    global _CONFIGURED
    lvl = getattr(logging, level.upper(), None)
    if not isinstance(lvl, int):
        raise ValueError(f"unknown log level {level!r}")
    root = logging.getLogger()
    if not _CONFIGURED:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname).1s %(name)s: %(message)s", "%H:%M:%S"))
        root.addHandler(handler)
        _CONFIGURED = True
    root.setLevel(lvl)


def get_logger(name: str) -> logging.Logger:
    return logging.getLogger(f"uwbf.{name}")


class RateLimitedLog:
    """Warns at most once per ``interval_s`` for each topic; counts what it held back and says so next time."""

    def __init__(self, log: logging.Logger, interval_s: float = 5.0, monotonic=time.monotonic) -> None:
        self._log = log
        self._interval = interval_s
        self._monotonic = monotonic
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}
        self._lock = threading.Lock()

    def warn(self, topic: str, message: str, *args: object) -> bool:
        """Logs the warning unless one for ``topic`` was logged within the interval; returns True if logged."""
        now = self._monotonic()
        with self._lock:
            last = self._last.get(topic)
            if last is not None and now - last < self._interval:
                self._held[topic] = self._held.get(topic, 0) + 1
                return False
            held = self._held.pop(topic, 0)
            self._last[topic] = now
        suffix = f" (+{held} similar since last warning)" if held else ""
        self._log.warning(message + suffix, *args)
        return True
