"""An independent MAVLink client for the tests: MAVSDK (the native `mavsdk` 4.x binding) arms, takes off
and lands the vehicle at the URL given as argv[1]. Prints one JSON line per step; exit 0 on success."""

from __future__ import annotations

import json
import sys
import time


def say(**kw) -> None:
    print(json.dumps(kw), flush=True)


def main(url: str, altitude_m: float) -> int:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    say(step="connection", result=str(sdk.add_any_connection(url)))
    system = sdk.first_autopilot(15.0)
    if system is None:
        say(step="discover", ok=False)
        return 1
    say(step="discover", ok=True)
    action, tel = Action(system), Telemetry(system)
    action.set_takeoff_altitude(altitude_m)
    action.arm()
    end = time.monotonic() + 3
    while time.monotonic() < end and not tel.armed():  # telemetry follows the next HEARTBEAT
        time.sleep(0.05)
    say(step="arm", armed=tel.armed())
    action.takeoff()
    say(step="takeoff")
    end = time.monotonic() + 25
    top = 0.0
    while time.monotonic() < end:
        top = max(top, tel.position().relative_altitude_m)
        if top > 0.8 * altitude_m:
            break
        time.sleep(0.1)
    say(step="climbed", relative_altitude_m=top, in_air=tel.in_air())
    action.land()
    say(step="land")
    end = time.monotonic() + 30
    while time.monotonic() < end and tel.armed():
        time.sleep(0.1)
    say(step="landed", armed=tel.armed(), in_air=tel.in_air(), relative_altitude_m=tel.position().relative_altitude_m)
    system.destroy()
    sdk.destroy()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1], float(sys.argv[2]) if len(sys.argv) > 2 else 1.5))
