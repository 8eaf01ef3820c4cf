"""The `uwbf` command tables: a name, a ``"module:function"`` target and a help line per command.

A command's module is imported only when it runs (``function(argv: list[str]) -> int | None``), so a drone
without the viewer extra still has every other command, and naming a sim module here is dispatch, not an
import (services never import sim). This module imports nothing of ours but the registry: the settings
loader reads the command names from it (a settings file has one table per command).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterable, Mapping

from services.registry import Registry


def module_available(name: str) -> bool:
    """Whether ``name`` can be imported in this install (an optional extra such as the viewer's rerun)."""
    try:
        return importlib.util.find_spec(name) is not None
    except ImportError:
        return False


class CommandTable:
    """``rows``: name -> ("module:function", help line)."""

    def __init__(self, what: str, rows: Mapping[str, tuple[str, str]]) -> None:
        self.registry = Registry(what, {name: target for name, (target, _) in rows.items()})
        self.help = {name: help_ for name, (_, help_) in rows.items()}

    def names(self) -> list[str]:
        return self.registry.names()

    def __contains__(self, name: object) -> bool:
        return name in self.registry

    def listing(self, names: Iterable[str] | None = None) -> str:
        """One aligned line per command: ``  name  help``."""
        names = list(self.names() if names is None else names)
        width = max(len(n) for n in names)
        return "\n".join(f"  {n:<{width}}  {self.help[n]}" for n in names)

    def run(self, name: str, argv: list[str]) -> int:
        """Imports the command's module, runs it and returns its exit status (None counts as 0)."""
        rc = self.registry.load(name)(argv)
        return 0 if rc is None else int(rc)


COMMANDS = CommandTable("command", {
    # services (one process each)
    "router": ("services.router:main", "run a Zenoh router (default tcp/127.0.0.1:7447)"),
    "follower": ("services.follower.service:main", "the follower control loop"),
    "sim-world": ("sim.world_service:main", "the simulated world (vehicle, target, UWB)"),
    "uwb-driver": ("services.uwb_driver.service:main", "the Qorvo UWB serial driver"),
    "px4-gateway": ("services.px4_gateway.service:main", "the one MAVLink link to PX4"),
    "mocap-bridge": ("services.mocap_bridge.service:main", "the Qualisys (QTM RT) bridge"),
    "viewer": ("services.viewer.service:main", "the Rerun live view"),
    "record": ("services.recorder.record:main", "record every sample to an MCAP file"),
    "replay": ("services.recorder.replay:main", "republish a recording"),
    # simulation and evaluation
    "sim": ("sim.launcher:main", "run a scenario through real processes (the main job)"),
    "evaluate": ("sim.evaluate.cli:main", "run scenarios in-process, lockstep, over seeds"),
    "tune": ("sim.evaluate.tune:main", "search controller gains over seeded evaluations"),
    "replay-flight": ("sim.evaluate.replay_flight:main", "replay a real flight's logs through the tracker"),
    "uwb": ("services.uwb_driver.tools:main", "UWB calibration tools (calibrate-offset, characterize)"),
    # debugging and operating
    "echo": ("services.tools.echo:main", "print decoded samples as JSON lines"),
    "hz": ("services.tools.hz:main", "print sample rates per key"),
    "status": ("services.tools.status:main", "list live services and sample ages"),
    "pub": ("services.tools.pub:main", "validate and publish one sample"),
    "control": ("services.tools.control:main", "operator requests: start | hold | land"),
    "schema": ("services.tools.schema:main", "print the JSON Schema of every message"),
    "bench": ("services.tools.bench:main", "benchmarks (uwbf bench --help lists them)"),
    "deploy": ("services.tools.deploy:main", "deployment: credentials (Zenoh configs, passwords, TLS), flood"),
})
