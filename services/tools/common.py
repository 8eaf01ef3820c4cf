"""What the short-lived tools share: settings parsing, a session that is connected before use, signals."""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
import time
from typing import Iterator

import zenoh

from services.runtime.config import CommonSettings, SettingsError, load_settings
from services.runtime.logs import get_logger, setup_logging
from services.runtime.session import open_session_retrying


@contextlib.contextmanager
def tool_session(settings: CommonSettings, name: str, wait_connected_s: float = 3.0, give_up_s: float | None = None) -> Iterator[tuple[zenoh.Session, threading.Event]]:
    """Opens a session, waits until it reaches a router or peer, yields (session, stop event), closes it."""
    setup_logging(settings.log_level)
    log = get_logger(name)
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        session = open_session_retrying(settings, stop, log, give_up_s=give_up_s)
    except SettingsError as exc:
        print(f"uwbf {name}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    if session is None:
        if not stop.is_set():
            print(f"uwbf {name}: no Zenoh router reachable at {', '.join(settings.connect) or 'tcp/127.0.0.1:7447'}", file=sys.stderr)
        raise SystemExit(0 if stop.is_set() else 1)
    try:
        if settings.mode == "client":
            deadline = time.monotonic() + wait_connected_s
            while not list(session.info.routers_zid()) and time.monotonic() < deadline and not stop.is_set():
                time.sleep(0.02)
            if not list(session.info.routers_zid()):
                log.warning("no Zenoh router reachable at %s yet; still trying", ", ".join(settings.connect) or "tcp/127.0.0.1:7447")
        yield session, stop
    finally:
        session.close()
        for s, h in old.items():
            signal.signal(s, h)


def keyexpr_error(text: str) -> str | None:
    """None if ``text`` is a valid Zenoh key expression, else why not (offline: no session needed)."""
    try:
        zenoh.KeyExpr(text)
    except (zenoh.ZError, ValueError, TypeError) as exc:
        why = str(exc).split(" at /")[0].split(": ", 1)[-1]
        return f"{text!r} is not a valid key expression: {why}"
    return None


def check_keyexpr(text: str, name: str) -> None:
    """Exits with status 2 and a one-line message if ``text`` is not a valid key expression."""
    err = keyexpr_error(text)
    if err is not None:
        print(f"uwbf {name}: {err}", file=sys.stderr)
        raise SystemExit(2)


def keyexpr_tool_settings(name: str, description: str, cls: type, argv: list[str] | None):
    """(settings, key expression) of a tool that takes an optional KEYEXPR (default ``uwbf/**``) and the
    settings of ``cls``; a bad key expression exits with status 2 and a one-line message."""
    parser = argparse.ArgumentParser(prog=f"uwbf {name}", description=description)
    parser.add_argument("keyexpr", nargs="?", default="uwbf/**", help="key expression (default uwbf/**)")
    settings, ns = load_settings(cls, name, argv, parser)
    check_keyexpr(ns.keyexpr, name)
    return settings, ns.keyexpr


def write_line(text: str) -> None:
    try:
        sys.stdout.write(text + "\n")
        sys.stdout.flush()
    except BrokenPipeError:  # `uwbf echo ... | head`
        raise SystemExit(0) from None


def latest_sim_time(session: zenoh.Session, wait_s: float) -> float | None:
    """The latest simulation time heard on uwbf/@sim/clock within ``wait_s`` s; None if none was heard."""
    from schemas.codec import DecodeError, decode
    from schemas.keys import SIM_CLOCK
    from schemas.sim import SimClock

    got: list[float] = []
    ev = threading.Event()

    def on_clock(sample) -> None:
        try:
            got.append(decode(sample.payload.to_bytes(), str(sample.encoding), expected=SimClock).stamp)
            ev.set()
        except DecodeError:
            pass

    sub = session.declare_subscriber(SIM_CLOCK, on_clock)
    ev.wait(wait_s)
    sub.undeclare()
    return got[-1] if got else None
