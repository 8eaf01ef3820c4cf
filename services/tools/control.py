"""`uwbf control start|hold|land [--vehicle V]`: the operator's requests to the follower."""

from __future__ import annotations

import argparse

from schemas.keys import VehicleKeys
from services.runtime.config import CommonSettings, load_settings
from services.tools.pub import publish_one


class ControlSettings(CommonSettings, kw_only=True):
    source: str = "operator"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwbf control", description="start: arm, take off and follow; hold: hover; land")
    parser.add_argument("action", choices=["start", "hold", "land"])
    settings, ns = load_settings(ControlSettings, "control", argv, parser)
    key = VehicleKeys(settings.vehicle).follower_control
    return publish_one(settings, key, {"action": ns.action, "source": settings.source}, name="control")
