"""`uwbf control start|hold|land [--vehicle V] [--timeout S] [--no-wait]`: the operator's requests to the follower,
confirmed.

The request goes out as a FollowerControl with a fresh ``id``; the tool then waits for a FollowerStatus of that
vehicle whose ``control_id`` is that id and prints the follower's ``control_result`` ("accepted: ...",
"ignored: ...", "refused: ..."). An operator is never told "done" for a request nobody took (issue 13.3).

Before sending, the tool asks who is there: no follower alive for the vehicle (liveliness token
``uwbf/<vehicle>/alive/follower``), or a follower alive without a clock (``clock_ready`` false in its health,
``uwbf/<vehicle>/health/follower``: a ``--clock sim`` follower before the simulation runs), and the request is
not sent at all (a request that cannot be taken now must not be acted on later by surprise).

Exit status: 0 confirmed (accepted or ignored), 1 not confirmed (no follower, no clock, no acknowledgement
within ``--timeout``, no router), 2 bad arguments, 4 refused by the follower. ``--no-wait`` sends the request
without an id and exits 0 at once (fire and forget: no acknowledgement is asked for).
"""

from __future__ import annotations

import argparse
import json
import secrets
import sys
import threading
import time
from typing import Annotated

import msgspec

from schemas.codec import encode, encoding_for
from schemas.follower import FollowerControl, FollowerStatus
from schemas.keys import SIM_CLOCK, VehicleKeys, alive_key
from services.runtime.bus import Bus
from services.runtime.config import CommonSettings, load_settings
from schemas.keys import health_key
from services.tools.common import latest_sim_time, tool_session, write_line

NAME = "control"
EXIT_CONFIRMED, EXIT_NOT_CONFIRMED, EXIT_REFUSED = 0, 1, 4


class ControlSettings(CommonSettings, kw_only=True):
    source: Annotated[str, msgspec.Meta(min_length=1, max_length=32, description="who asks (shown in the follower's log)")] = "operator"
    timeout: Annotated[float, msgspec.Meta(gt=0.0, le=600.0, description="wall time to wait for the follower's acknowledgement, s")] = 3.0
    wait: Annotated[bool, msgspec.Meta(description="wait for the follower's acknowledgement (--no-wait: send without an id, exit 0 at once)")] = True


def exit_status(result: str) -> int:
    """The exit status for a follower's ``control_result`` ("refused: ..." is the only failure)."""
    return EXIT_REFUSED if result.strip().lower().startswith("refused") else EXIT_CONFIRMED


def fresh_id() -> int:
    """A request id no other operator's request is likely to carry (31 random bits)."""
    return secrets.randbits(31)


def follower_alive(session, vehicle: str, timeout_s: float) -> bool:
    for reply in session.liveliness().get(alive_key(vehicle, "follower"), timeout=timeout_s):
        if getattr(reply, "ok", None) is not None:
            return True
    return False


def follower_health(session, vehicle: str, timeout_s: float) -> dict | None:
    """The follower's health report, or None when it did not answer."""
    for reply in session.get(health_key(vehicle, "follower"), timeout=timeout_s):
        ok = getattr(reply, "ok", None)
        if ok is None:
            continue
        try:
            report = json.loads(ok.payload.to_bytes())
        except ValueError:
            continue
        if isinstance(report, dict):
            return report
    return None


def why_not_ready(session, vehicle: str, timeout_s: float) -> str | None:
    """Why no follower of ``vehicle`` can take a request now (None: one is alive with a clock, or it did not say)."""
    if not follower_alive(session, vehicle, timeout_s):
        return f"no follower alive for vehicle {vehicle!r} (no liveliness token {alive_key(vehicle, 'follower')})"
    health = follower_health(session, vehicle, timeout_s)
    if health is not None and health.get("clock_ready") is False:
        dropped = health.get("dropped_before_clock")
        extra = f"; it has dropped {dropped} input(s) so far" if dropped else ""
        return (f"the follower of {vehicle!r} is alive but has no clock yet (clock {health.get('clock', '?')}: "
                f"no sample of {SIM_CLOCK} reached it; is the simulation running?){extra}")
    return None


def sim_stamp(session, wait_s: float) -> float:
    """The latest simulation time heard within ``wait_s`` (0.0 if none: a control's stamp is informative only)."""
    t = latest_sim_time(session, wait_s)
    return 0.0 if t is None else t


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="uwbf control",
        description="start: arm, take off and follow; hold: stop following, hover; land. Waits for the follower's acknowledgement.",
        epilog="exit status: 0 confirmed (accepted or ignored), 1 not confirmed (says why), 2 bad arguments, 4 refused",
    )
    parser.add_argument("action", choices=["start", "hold", "land"])
    settings, ns = load_settings(ControlSettings, NAME, argv, parser)
    return run(settings, ns.action)


def run(settings: ControlSettings, action: str) -> int:
    vehicle = settings.vehicle
    key = VehicleKeys(vehicle).follower_control
    give_up_s = max(3.0, settings.timeout)
    with tool_session(settings, NAME, give_up_s=give_up_s) as (session, stop):
        if settings.wait:
            why = why_not_ready(session, vehicle, timeout_s=min(1.0, settings.timeout))
            if why is not None:
                print(f"uwbf control: {action} not sent: {why}", file=sys.stderr)
                return EXIT_NOT_CONFIRMED
        request_id = None if not settings.wait else fresh_id()
        acks: list[FollowerStatus] = []
        statuses = [0]
        got_ack = threading.Event()
        bus = Bus(session, vehicle, settings.encoding)

        def on_status(rec) -> None:
            statuses[0] += 1
            if request_id is not None and rec.msg.control_id == request_id:
                acks.append(rec.msg)
                got_ack.set()

        try:
            if settings.wait:
                bus.subscribe("follower/status", on_status, FollowerStatus)
            stamp = time.time() if settings.clock == "wall" else sim_stamp(session, min(1.0, settings.timeout))
            msg = FollowerControl(stamp=stamp, action=action, source=settings.source, id=request_id)
            pub = session.declare_publisher(key, encoding=encoding_for(FollowerControl, settings.encoding))
            t_sent = time.monotonic()
            pub.put(encode(msg, settings.encoding))
            if not settings.wait:
                time.sleep(0.2)  # let the router forward it before the session closes
                pub.undeclare()
                return EXIT_CONFIRMED
            deadline = t_sent + settings.timeout
            while not got_ack.is_set() and not stop.is_set() and time.monotonic() < deadline:
                got_ack.wait(min(0.05, max(0.0, deadline - time.monotonic())))
            pub.undeclare()
            if stop.is_set() and not got_ack.is_set():
                print(f"uwbf control: interrupted before the follower acknowledged {action} (request {request_id})", file=sys.stderr)
                return EXIT_NOT_CONFIRMED
            if acks:
                st = acks[0]
                result = st.control_result or "acknowledged"
                status = exit_status(result)
                line = f"follower {vehicle}: {action}: {result} (request {request_id}, mode {st.mode}, after {time.monotonic() - t_sent:.2f} s)"
                if settings.json:
                    write_line(json.dumps({"vehicle": vehicle, "action": action, "id": request_id, "result": result,
                                           "mode": st.mode, "confirmed": status == EXIT_CONFIRMED}))
                if status == EXIT_CONFIRMED:
                    if not settings.json:
                        write_line(line)
                else:
                    print(f"uwbf control: {line}", file=sys.stderr)
                return status
            why = why_not_ready(session, vehicle, timeout_s=1.0)
            if why is None:
                heard = (f"its status arrives ({statuses[0]} in {settings.timeout:g} s) but" if statuses[0]
                         else "it published no status and")
                why = f"the follower of {vehicle!r} is alive, {heard} did not acknowledge request {request_id} within {settings.timeout:g} s"
            print(f"uwbf control: {action} not confirmed: {why}", file=sys.stderr)
            return EXIT_NOT_CONFIRMED
        finally:
            bus.close()
