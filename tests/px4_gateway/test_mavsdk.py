"""An independent client accepts the emulator: MAVSDK (native `mavsdk` 4.x) arms, takes off and lands it."""

from __future__ import annotations

import sys

import pytest

from sim.devices.mavlink_vehicle import run_emulator_thread
from tests.conftest import read_json_lines
from tests.px4_gateway.mavpeer import free_udp_port, make_vehicle

pytest.importorskip("mavsdk")


def test_mavsdk_arms_takes_off_and_lands(procs):
    port = free_udp_port()
    veh = make_vehicle(COM_DISARM_LAND=0.5, land_detect_s=1.0, takeoff_climb_m_s=1.5, land_crawl_height_m=0.3)
    client = procs.start([sys.executable, "-m", "tests.px4_gateway.mavsdk_client", f"udpin://127.0.0.1:{port}", "1.5"])
    th = run_emulator_thread(veh, f"udpout:127.0.0.1:{port}")
    try:
        out, err = client.communicate(timeout=60)
    finally:
        th.stop()
    steps = {d["step"]: d for d in read_json_lines(out)}
    assert client.returncode == 0, err[-2000:]
    assert steps["discover"]["ok"] and steps["arm"]["armed"]
    assert steps["climbed"]["relative_altitude_m"] > 1.2 and steps["climbed"]["in_air"]
    assert steps["landed"]["armed"] is False and abs(steps["landed"]["relative_altitude_m"]) < 0.2
    # what MAVSDK used: the PX4 commands, and the capabilities it asked for
    cmds = {c for _, c, _ in th.emu.commands}
    assert {400, 22, 21} <= cmds
    assert th.emu.peer_heartbeats > 0
