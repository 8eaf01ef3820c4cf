"""`uwbf status`: the live services of each vehicle (liveliness), their health, and sample ages per key."""

from __future__ import annotations

import json
import threading
import time
from typing import Annotated

import msgspec
import zenoh

from schemas.codec import DecodeError, decode
from schemas.keys import ALL_ALIVE
from services.runtime.config import CommonSettings, load_settings
from schemas.keys import ALL_HEALTH
from services.tools.common import tool_session, write_line


class StatusSettings(CommonSettings, kw_only=True):
    """List the live services of every vehicle, their health and the age of each key's latest sample."""

    window: Annotated[float, msgspec.Meta(gt=0.0, le=3600.0, description="seconds to listen for samples before reporting")] = 1.0
    watch: Annotated[bool, msgspec.Meta(description="keep reporting, once per window")] = False


def live_services(session: zenoh.Session, timeout_s: float = 0.5) -> dict[str, list[str]]:
    """{vehicle: [service, ...]} from the liveliness tokens present now."""
    out: dict[str, list[str]] = {}
    for reply in session.liveliness().get(ALL_ALIVE, timeout=timeout_s):
        if reply.ok is None:
            continue
        parts = str(reply.ok.key_expr).split("/")
        if len(parts) == 4:
            out.setdefault(parts[1], []).append(parts[3])
    return {v: sorted(s) for v, s in sorted(out.items())}


def health_reports(session: zenoh.Session, timeout_s: float = 0.5) -> dict[str, dict]:
    out = {}
    for reply in session.get(ALL_HEALTH, timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            out[str(reply.ok.key_expr)] = json.loads(reply.ok.payload.to_bytes())
        except ValueError:
            continue
    return out


def main(argv: list[str] | None = None) -> int:
    settings, _ = load_settings(StatusSettings, "status", argv)
    latest: dict[str, tuple[float, float | None]] = {}  # key -> (monotonic arrival, stamp)
    lock = threading.Lock()
    with tool_session(settings, "status") as (session, stop):

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            stamp = None
            try:
                stamp = decode(sample.payload.to_bytes(), str(sample.encoding), key=key).stamp
            except DecodeError:
                pass
            with lock:
                latest[key] = (time.monotonic(), stamp)

        sub = session.declare_subscriber("uwbf/**", on_sample)
        while True:
            if stop.wait(settings.window):
                break
            services = live_services(session)
            health = health_reports(session)
            now = time.monotonic()
            with lock:
                ages = {k: {"age_s": round(now - t, 3), "stamp": s} for k, (t, s) in sorted(latest.items())}
            report = {"vehicles": {v: {"services": s} for v, s in services.items()}, "keys": ages, "health": health}
            if settings.json:
                write_line(json.dumps(report))
            else:
                write_line(f"--- uwbf status {time.strftime('%H:%M:%S')}")
                if not services:
                    write_line("no live services")
                for v, s in services.items():
                    write_line(f"vehicle {v}: {', '.join(s)}")
                for hk, h in health.items():
                    bad = h.get("invalid_total", 0)
                    extra = {k: v for k, v in h.items() if k not in ("service", "vehicle", "received", "invalid", "published", "invalid_total")}
                    write_line(f"  {hk}: invalid samples {bad}; {json.dumps(extra, default=str)}")
                for k, a in ages.items():
                    write_line(f"  {a['age_s']:7.3f} s ago  {k}")
            if not settings.watch:
                break
        sub.undeclare()
    return 0
