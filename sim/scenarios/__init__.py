"""Scenarios: TOML files (sim/scenarios/NAME.toml) naming the target, follower, sensor and vehicle set-up.

``load_scenario("paper-sim")`` or ``load_scenario("path/to/file.toml")``; ``Scenario.with_overrides`` applies
the command line's ``--controller``, ``--config``, ``--sensor`` and ``--seed``. A bad file or value raises
ScenarioError naming the key (the CLIs turn it into exit status 2).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from services.runtime.config import read_toml
from sim.sensors import MODELS
from sim.sensors.base import AOA_GEOMETRIES, DEFAULT_AOA_GEOMETRY

HERE = Path(__file__).resolve().parent
SENSOR_MODELS = tuple(MODELS.names())
# the tracker models the sensor: [sensor] aoa_geometry (how the device forms the AoA) gives the follower's
# tracker_aoa_geometry (written nowhere else in a scenario; a contradicting value is refused)
TRACKER_AOA_GEOMETRY = {"3d": "array", "planar": "planar"}
ESTIMATE_GRADES = ("mocap", "gps", "px4-sitl")  # sim/vehicle/params.py; px4-sitl: sim/vehicle/px4_sitl.py
_TOP_KEYS = {"name", "description", "duration_s", "seed", "follower", "target", "sensor", "vehicle", "evaluate"}
# [evaluate]: the metric settings sim/evaluate/metrics.py MetricSpec reads (the other tables are checked by
# their owners: the follower config, sim/targets, sim/sensors, sim/vehicle)
EVALUATE_KEYS = {"settle_band_m", "settle_hold_s", "aoa_exclude_s"}


class ScenarioError(ValueError):
    """A scenario that cannot be loaded; the message names the file and the key."""


@dataclass(frozen=True)
class Scenario:
    """One scenario. Times in s; the tables are passed on to the parts that own them (see docs/contracts.md)."""

    name: str
    duration_s: float
    seed: int = 1
    description: str = ""
    follower: dict[str, Any] = field(default_factory=dict)  # config (preset or path), controller, overrides
    target: dict[str, Any] = field(default_factory=dict)  # kind + parameters (sim/targets)
    sensor: dict[str, Any] = field(default_factory=dict)  # model + parameters (sim/sensors)
    vehicle: dict[str, Any] = field(default_factory=dict)  # estimate grade, wind, PX4 parameters (sim/vehicle)
    evaluate: dict[str, Any] = field(default_factory=dict)  # metric settings (settle band ...)
    path: str | None = None

    @property
    def controller(self) -> str:
        return str(self.follower.get("controller", "paper"))

    @property
    def config(self) -> str:
        return str(self.follower.get("config", "paper-sim"))

    @property
    def follower_overrides(self) -> dict[str, Any]:
        """Follower config fields set in the scenario besides the preset and the controller, and the ones
        the scenario derives for the follower (tracker_aoa_geometry from the sensor's aoa_geometry)."""
        over = {k: v for k, v in self.follower.items() if k not in ("config", "controller")}
        over["tracker_aoa_geometry"] = tracker_aoa_geometry(self.sensor)
        return over

    def with_overrides(
        self,
        controller: str | None = None,
        config: str | None = None,
        sensor: str | None = None,
        seed: int | None = None,
        duration_s: float | None = None,
    ) -> "Scenario":
        """A copy with the command line's choices applied. ``sensor`` is a model name or a TOML file."""
        follower = copy.deepcopy(self.follower)
        if controller is not None:
            follower["controller"] = controller
        if config is not None:
            follower["config"] = config
        sensor_tbl = copy.deepcopy(self.sensor)
        if sensor is not None:
            sensor_tbl = _sensor_override(sensor_tbl, sensor)
        _check_aoa_geometry(follower, sensor_tbl, "--sensor" if sensor is not None else (self.path or self.name))
        out = replace(self, follower=follower, sensor=sensor_tbl)
        if seed is not None:
            out = replace(out, seed=int(seed))
        if duration_s is not None:
            if not duration_s > 0:
                raise ScenarioError(f"duration_s must be > 0 (got {duration_s})")
            out = replace(out, duration_s=float(duration_s))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "description": self.description,
            "duration_s": self.duration_s,
            "seed": self.seed,
            "follower": copy.deepcopy(self.follower),
            "target": copy.deepcopy(self.target),
            "sensor": copy.deepcopy(self.sensor),
            "vehicle": copy.deepcopy(self.vehicle),
            "evaluate": copy.deepcopy(self.evaluate),
        }


def _sensor_override(table: dict, sensor: str) -> dict:
    if sensor in SENSOR_MODELS:
        table["model"] = sensor
        return table
    p = Path(sensor)
    if not p.is_file():
        raise ScenarioError(f"--sensor {sensor!r}: neither a model ({', '.join(SENSOR_MODELS)}) nor a TOML file")
    doc = _read_toml(p)
    new = doc.get("sensor", doc)
    if not isinstance(new, dict):
        raise ScenarioError(f"{p}: [sensor] must be a table")
    _check_sensor(new, str(p))
    return dict(new)


def _read_toml(p: Path) -> dict:
    try:
        return read_toml(p, f"scenario {p}")
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def tracker_aoa_geometry(sensor: dict) -> str:
    """The follower's tracker_aoa_geometry for a [sensor] table: "array" for the two-antenna baseline
    ("3d", the default), "planar" for the paper's simulated azimuth."""
    return TRACKER_AOA_GEOMETRY[sensor.get("aoa_geometry", DEFAULT_AOA_GEOMETRY)]


def _check_aoa_geometry(follower: dict, sensor: dict, where: str) -> None:
    given = follower.get("tracker_aoa_geometry")
    if given is not None and given != tracker_aoa_geometry(sensor):
        geo = sensor.get("aoa_geometry", DEFAULT_AOA_GEOMETRY)
        raise ScenarioError(
            f"{where}: follower.tracker_aoa_geometry = {given!r} contradicts sensor.aoa_geometry = {geo!r} (which means "
            f"{tracker_aoa_geometry(sensor)!r} for the tracker); leave tracker_aoa_geometry out, the scenario derives it"
        )


def _check_sensor(tbl: dict, where: str) -> None:
    model = tbl.get("model", "gaussian")
    if model not in SENSOR_MODELS:
        raise ScenarioError(f"{where}: sensor.model = {model!r}; use one of {', '.join(SENSOR_MODELS)}")
    geo = tbl.get("aoa_geometry", DEFAULT_AOA_GEOMETRY)
    if geo not in AOA_GEOMETRIES:
        raise ScenarioError(f"{where}: sensor.aoa_geometry = {geo!r}; use one of {', '.join(AOA_GEOMETRIES)}")
    for k, v in tbl.items():
        if k.endswith(("_m", "_deg", "_rate", "_frac", "_s")) and isinstance(v, (int, float)) and not isinstance(v, bool) and v < 0:
            raise ScenarioError(f"{where}: sensor.{k} must be >= 0 (got {v})")


def _check_evaluate(tbl: dict, where: str) -> None:
    unknown = sorted(set(tbl) - EVALUATE_KEYS)
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) in [evaluate]: {', '.join(unknown)} (known: {', '.join(sorted(EVALUATE_KEYS))})")
    for k in ("settle_band_m", "settle_hold_s"):
        v = tbl.get(k, 1.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            raise ScenarioError(f"{where}: evaluate.{k} must be a number > 0 (got {v!r})")
    win = tbl.get("aoa_exclude_s", [])
    ok = isinstance(win, list) and all(
        isinstance(w, list) and len(w) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in w) and w[0] <= w[1]
        for w in win
    )
    if not ok:
        raise ScenarioError(f"{where}: evaluate.aoa_exclude_s must be a list of [t0_s, t1_s] pairs with t0 <= t1 (got {win!r})")


def names() -> list[str]:
    """The names of the scenarios shipped in sim/scenarios/."""
    return sorted(p.stem for p in HERE.glob("*.toml"))


def parse_scenario(doc: dict, where: str = "<scenario>", path: str | None = None) -> Scenario:
    """Validates a parsed TOML document into a Scenario; raises ScenarioError naming the key."""
    unknown = sorted(set(doc) - _TOP_KEYS)
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(_TOP_KEYS))})")
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{where}: `name` must be a non-empty string")
    dur = doc.get("duration_s")
    if isinstance(dur, bool) or not isinstance(dur, (int, float)) or not dur > 0:
        raise ScenarioError(f"{where}: `duration_s` must be a number > 0 (got {dur!r})")
    seed = doc.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{where}: `seed` must be an integer >= 0 (got {seed!r})")
    tables = {}
    for t in ("follower", "target", "sensor", "vehicle", "evaluate"):
        v = doc.get(t, {})
        if not isinstance(v, dict):
            raise ScenarioError(f"{where}: [{t}] must be a table")
        tables[t] = dict(v)
    if "kind" not in tables["target"]:
        raise ScenarioError(f"{where}: target.kind is missing")
    _check_sensor(tables["sensor"], where)
    _check_aoa_geometry(tables["follower"], tables["sensor"], where)
    _check_evaluate(tables["evaluate"], where)
    est = tables["vehicle"].get("estimate", "mocap")
    if est not in ESTIMATE_GRADES:
        raise ScenarioError(f"{where}: vehicle.estimate = {est!r}; use {', '.join(ESTIMATE_GRADES)}")
    return Scenario(
        name=name,
        duration_s=float(dur),
        seed=seed,
        description=str(doc.get("description", "")),
        path=path,
        **tables,
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (``paper-sim``) or a TOML file by path; raises ScenarioError."""
    s = str(name_or_path)
    p = Path(s)
    if not (s.endswith(".toml") or p.is_file()):
        p = HERE / f"{s}.toml"
        if not p.is_file():
            raise ScenarioError(f"unknown scenario {s!r}; known: {', '.join(names())} (or give a .toml path)")
    return parse_scenario(_read_toml(p), str(p), str(p))


def add_run_arguments(p) -> None:
    """The flags `uwbf evaluate` and `uwbf sim` share: which scenario, its overrides, and the run folder."""
    from services.follower.controllers import CONTROLLERS

    p.add_argument("--scenario", default="paper-sim", help="scenario name (sim/scenarios/NAME.toml) or a .toml path")
    p.add_argument("--seed", type=int, default=None, help="(first) seed (default: the scenario's)")
    p.add_argument("--controller", default=None, help=f"controller: {CONTROLLERS.choices()} (overrides the scenario)")
    p.add_argument("--config", default=None, help="follower preset name or TOML path (overrides the scenario)")
    p.add_argument("--sensor", default=None, help=f"sensor model ({MODELS.choices()}) or a TOML file with [sensor]")
    p.add_argument("--duration-s", dest="duration", type=float, default=None, help="override the scenario's duration, s")
    p.add_argument("--duration", dest="duration", type=float, default=None, help=__import__("argparse").SUPPRESS)  # the old spelling, hidden
    p.add_argument("--out", default=None, help="run folder (default runs/<scenario>-<time>/)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNGs")
    p.add_argument("--json", action="store_true", help="print one JSON object (the summary) on stdout")


__all__ = ["Scenario", "ScenarioError", "add_run_arguments", "load_scenario", "names", "parse_scenario"]
