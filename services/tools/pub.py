"""`uwbf pub KEY JSON`: validate and publish one sample; `stamp` is filled from the clock when left out."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

from schemas.codec import DecodeError, encode, encoding_for, from_builtins
from schemas.keys import SIM_CLOCK, type_for_key
from schemas.sim import SimClock
from services.runtime.config import CommonSettings, load_settings
from services.tools.common import tool_session


class PubSettings(CommonSettings, kw_only=True):
    pass


def deployment_now(session, settings: CommonSettings, stop: threading.Event, timeout_s: float = 3.0) -> float:
    """Now on the deployment's clock: wall clock, or the latest uwbf/@sim/clock tick."""
    if settings.clock == "wall":
        return time.time()
    got: list[float] = []
    ev = threading.Event()

    def on_clock(sample):
        try:
            from schemas.codec import decode

            got.append(decode(sample.payload.to_bytes(), str(sample.encoding), expected=SimClock).stamp)
            ev.set()
        except DecodeError:
            pass

    sub = session.declare_subscriber(SIM_CLOCK, on_clock)
    ev.wait(timeout_s)
    sub.undeclare()
    if not got:
        print("uwbf pub: no simulation clock on uwbf/@sim/clock; give `stamp` explicitly", file=sys.stderr)
        raise SystemExit(1)
    return got[-1]


def publish_one(settings: CommonSettings, key: str, fields: dict, name: str = "pub") -> int:
    msg_type = type_for_key(key)
    if msg_type is None:
        print(f"uwbf {name}: {key!r} is not a key that carries a typed sample (uwbf/<vehicle>/<topic>)", file=sys.stderr)
        return 2
    with tool_session(settings, name, give_up_s=10.0) as (session, stop):
        if "stamp" not in fields:
            fields = dict(fields, stamp=deployment_now(session, settings, stop))
        try:
            msg = from_builtins(msg_type, fields)
        except DecodeError as exc:
            print(f"uwbf {name}: {exc}", file=sys.stderr)
            return 2
        pub = session.declare_publisher(key, encoding=encoding_for(msg_type, settings.encoding))
        pub.put(encode(msg, settings.encoding))
        time.sleep(0.2)  # let the router forward it before the session closes
        pub.undeclare()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwbf pub", description="validate and publish one sample")
    parser.add_argument("key", help="a concrete key, e.g. uwbf/uav1/follower/control")
    parser.add_argument("sample", help="the sample as JSON; stamp may be left out")
    settings, ns = load_settings(PubSettings, "pub", argv, parser)
    try:
        fields = json.loads(ns.sample)
    except ValueError as exc:
        print(f"uwbf pub: the sample is not JSON: {exc}", file=sys.stderr)
        return 2
    if not isinstance(fields, dict):
        print("uwbf pub: the sample must be a JSON object", file=sys.stderr)
        return 2
    return publish_one(settings, ns.key, fields)
