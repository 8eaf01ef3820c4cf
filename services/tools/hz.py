"""`uwbf hz KEYEXPR`: sample rate per key, printed every --window seconds."""

from __future__ import annotations

import collections
import json
import threading
import time
from typing import Annotated

import msgspec
import zenoh

from services.runtime.config import CommonSettings
from services.tools.common import keyexpr_tool_settings, tool_session, write_line


class HzSettings(CommonSettings, kw_only=True):
    window: Annotated[float, msgspec.Meta(gt=0.0, le=3600.0, description="seconds between reports")] = 1.0
    count: Annotated[int, msgspec.Meta(ge=0, description="stop after this many reports (0: never)")] = 0


def main(argv: list[str] | None = None) -> int:
    settings, keyexpr = keyexpr_tool_settings("hz", "print sample rates per key", HzSettings, argv)
    counts: collections.Counter = collections.Counter()
    lock = threading.Lock()
    with tool_session(settings, "hz") as (session, stop):

        def on_sample(sample: zenoh.Sample) -> None:
            with lock:
                counts[str(sample.key_expr)] += 1

        sub = session.declare_subscriber(keyexpr, on_sample)
        reports = 0
        t0 = time.monotonic()
        while not stop.wait(settings.window):
            t1 = time.monotonic()
            with lock:
                snap = dict(counts)
                counts.clear()
            rates = {k: round(v / (t1 - t0), 2) for k, v in sorted(snap.items())}
            t0 = t1
            if settings.json:
                write_line(json.dumps({"window_s": settings.window, "rates_hz": rates}))
            else:
                write_line(f"--- {time.strftime('%H:%M:%S')}")
                for k, r in rates.items():
                    write_line(f"{r:9.2f} Hz  {k}")
            reports += 1
            if settings.count and reports >= settings.count:
                break
        sub.undeclare()
    return 0
