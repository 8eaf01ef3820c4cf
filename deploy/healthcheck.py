#!/usr/bin/env python3
"""Container / unit health from Zenoh liveliness: exit 0 if ``uwbf/<vehicle>/alive/<service>`` is held.

    uwbf-healthcheck [--connect tcp/router:7447] [--vehicle uav1] [--timeout-s 2] SERVICE
    uwbf-healthcheck --connect tcp/127.0.0.1:7447 router     # the router answers (a session reaches it)

Exit 1 when the token is absent or the router is unreachable within the timeout. The endpoint: --connect,
else UWBF_CONNECT (comma-separated), else the one in ZENOH_CONFIG (which also gives the credentials), else
tcp/127.0.0.1:7447.
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uwbf-healthcheck", description=__doc__.splitlines()[0])
    p.add_argument("service", help="service name (follower, sim-world, viewer, ...) or 'router'")
    p.add_argument("--connect", action="append", default=None, help="Zenoh endpoint (default $UWBF_CONNECT or tcp/127.0.0.1:7447)")
    p.add_argument("--vehicle", default=os.environ.get("UWBF_VEHICLE") or "uav1")
    p.add_argument("--timeout-s", type=float, default=2.0)
    a = p.parse_args(argv)
    import zenoh

    from schemas.keys import alive_key
    from services.runtime.config import CommonSettings, SettingsError
    from services.runtime.session import zenoh_config

    connect = a.connect or [e for e in (os.environ.get("UWBF_CONNECT") or "").split(",") if e]
    if not connect and not os.environ.get("ZENOH_CONFIG"):
        connect = ["tcp/127.0.0.1:7447"]
    try:
        cfg = zenoh_config(CommonSettings(connect=connect, vehicle=a.vehicle))
        cfg.insert_json5("connect/timeout_ms", str(int(a.timeout_s * 1000)))  # never wait longer than asked
        session = zenoh.open(cfg)
    except (SettingsError, zenoh.ZError) as exc:
        print(f"unhealthy: {exc}", file=sys.stderr)
        return 1
    try:
        deadline = time.monotonic() + a.timeout_s
        while not list(session.info.routers_zid()):
            if time.monotonic() > deadline:
                print(f"unhealthy: no router at {', '.join(connect)}", file=sys.stderr)
                return 1
            time.sleep(0.05)
        if a.service == "router":
            print("healthy: router reachable")
            return 0
        key = alive_key(a.vehicle, a.service)
        for reply in session.liveliness().get(key, timeout=max(0.2, deadline - time.monotonic())):
            if reply.ok is not None:
                print(f"healthy: {key}")
                return 0
        print(f"unhealthy: no liveliness token {key}", file=sys.stderr)
        return 1
    finally:
        session.close()


if __name__ == "__main__":
    raise SystemExit(main())
