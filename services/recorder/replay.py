"""`uwbf replay FILE.mcap [--speed K | --as-fast]`: republishes a recording with its original keys and encodings.

Pace: the recorded receive times (MCAP log_time), scaled by ``--speed`` (2: twice as fast), or no waiting
at all with ``--as-fast``. The sim clock is replayed too, so services with ``--clock sim`` follow the
replay. Replayed samples are published with congestion control BLOCK (none is dropped on the way out).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Annotated

import msgspec
import zenoh

from schemas.codec import DecodeError
from services.recorder.mcap_format import from_stored
from services.recorder.store import read_samples
from services.runtime import CommonSettings, RateLimitedLog, ServiceContext, load_settings, run_service


class ReplaySettings(CommonSettings, kw_only=True):
    """Republish a recording."""

    speed: Annotated[float, msgspec.Meta(gt=0.0, le=10000.0, description="replay speed over the recorded pace")] = 1.0
    as_fast: Annotated[bool, msgspec.Meta(description="publish as fast as possible (ignore the recorded pace)")] = False
    start_delay_s: Annotated[float, msgspec.Meta(ge=0.0, le=60.0, description="wait before the first sample (lets subscribers connect)")] = 0.5


def due_offset_s(log_time_ns: int, first_log_time_ns: int, speed: float) -> float:
    """Seconds after the replay's start at which a sample recorded at ``log_time_ns`` is due."""
    return max(0.0, (log_time_ns - first_log_time_ns) / 1e9 / speed)


def replay(ctx: ServiceContext, path: str) -> dict:
    settings: ReplaySettings = ctx.settings
    warn = RateLimitedLog(ctx.log)
    publishers: dict[tuple[str, str], zenoh.Publisher] = {}
    counts = {"published": 0, "skipped": 0}
    if settings.mode == "client":  # reach the router before publishing, or the first samples go nowhere
        deadline = time.monotonic() + 5.0
        while not list(ctx.session.info.routers_zid()) and time.monotonic() < deadline:
            if ctx.stop.wait(0.02):
                return counts
    if settings.start_delay_s and ctx.stop.wait(settings.start_delay_s):
        return counts
    with open(path, "rb") as fh:
        first: int | None = None
        start = time.monotonic()
        for rec in read_samples(fh):
            if ctx.stop.is_set():
                break
            if first is None:
                first = rec.log_time_ns
                start = time.monotonic()
            if not settings.as_fast:
                due = start + due_offset_s(rec.log_time_ns, first, settings.speed)
                delay = due - time.monotonic()
                if delay > 0 and ctx.stop.wait(delay):
                    break
            try:
                key, encoding, payload = from_stored(rec.key, rec.message_encoding, rec.metadata, rec.data)
            except (DecodeError, ValueError) as exc:
                counts["skipped"] += 1
                warn.warn("bad:" + rec.key, "skipped a stored sample on %s: %s", rec.key, exc)
                continue
            pub = publishers.get((key, encoding))
            if pub is None:
                kw = {"encoding": zenoh.Encoding(encoding)} if encoding else {}
                pub = publishers[(key, encoding)] = ctx.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK, **kw)
            pub.put(payload)
            counts["published"] += 1
            ctx.health.update(counts)
    for pub in publishers.values():
        pub.undeclare()
    ctx.log.info("replayed %d samples from %s (%d skipped)", counts["published"], path, counts["skipped"])
    return counts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwbf replay", description="republish a recording (MCAP)")
    parser.add_argument("file", help="recording (.mcap) written by uwbf record")
    settings, ns = load_settings(ReplaySettings, "replay", argv, parser)
    try:
        with open(ns.file, "rb") as fh:
            head = fh.read(8)
    except OSError as exc:
        print(f"uwbf replay: cannot read {ns.file}: {exc.strerror}", file=sys.stderr)
        return 2
    if not head.startswith(b"\x89MCAP"):
        print(f"uwbf replay: {ns.file} is not an MCAP file", file=sys.stderr)
        return 2
    return run_service("replay", settings, lambda ctx: replay(ctx, ns.file), claim=False)
