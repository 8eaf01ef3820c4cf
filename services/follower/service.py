"""`uwbf follower`: the FollowerCore wired to Zenoh (thin shell; the logic is in core.py).

Reads uwb/measurement, vehicle/state, vehicle/event, follower/control (and, with the setting ``peers``, every
other vehicle's vehicle/state for the drone-to-drone guard); writes vehicle/setpoint (every tick
while streaming, and on each control step), vehicle/command (on transitions) and follower/status (on EVERY
tick, stamped with the tick's time: the simulated world paces itself on these stamps). Callbacks only queue
the samples in a bounded Inbox; one loop feeds the core in arrival order, with now = the service clock (wall or
--clock sim).

The inbox holds at most one UWB sample (the newest by stamp: a later-stamped one replaces it, an
older-stamped one is dropped, either way counted) and one tick, and per other kind a bounded queue (its oldest dropped and counted when
full), so a flood cannot build a backlog that the loop would then work through on stale times. Before a --clock
sim follower has its first clock sample, operator controls wait (bounded, the newest kept) and are handled
once the clock starts; other inputs are dropped and counted (they carry times the core cannot judge yet).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import Counter, deque
from typing import Annotated, Any

import msgspec

from schemas.follower import FollowerControl
from schemas.keys import ALL_VEHICLES, parse_key, vehicle_key
from schemas.uwb import UwbMeasurement
from schemas.vehicle import VehicleEvent, VehicleState
from services.follower.config import FollowerConfig, load_preset
from services.follower.controllers import CONTROLLERS
from services.follower.core import FollowerCore, FollowerOutput
from services.runtime import CommonSettings, RateLimitedLog, ServiceContext, load_settings, run_service

SERVICE = "follower"


class FollowerSettings(CommonSettings, kw_only=True):
    """The follower control loop."""

    controller: Annotated[str, msgspec.Meta(description=f"control law: {CONTROLLERS.choices()}")] = "paper"
    config: Annotated[str, msgspec.Meta(description="follower configuration: preset name (paper-sim, paper-real) or a TOML path")] = "paper-sim"
    auto_start: Annotated[bool, msgspec.Meta(description="start (arm, take off, follow) without an operator's start: simulation only")] = False
    tick_hz: Annotated[float, msgspec.Meta(gt=0.0, le=100.0, description="setpoint stream and status rate, Hz")] = 10.0
    peers: Annotated[bool, msgspec.Meta(description="drone-to-drone guard: read every other vehicle's vehicle/state (one shared NED frame) and keep peer_min_distance_m to each")] = False
    set: Annotated[list[str], msgspec.Meta(description="override of a FollowerConfig field, field=value")] = []


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``["kp=2.0", "tag=null"]`` -> ``{"kp": 2.0, "tag": None}``; ValueError for an item without '='."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"override {item!r} is not field=value")
        raw = raw.strip()
        try:
            value = json.loads(raw)
        except ValueError:
            value = raw
        out[name] = value
    return out


def build_config(settings: FollowerSettings) -> FollowerConfig:
    """The preset or file named by ``config`` with the ``set`` overrides; SystemExit(2) naming the setting."""
    try:
        config = load_preset(settings.config)
    except ValueError as exc:
        _settings_error("config", exc)
    try:
        return config.with_overrides(parse_overrides(settings.set))
    except ValueError as exc:
        _settings_error("set", exc)
    raise AssertionError("unreachable")


def _settings_error(name: str, exc: Exception) -> None:
    print(f"uwbf {SERVICE}: setting `{name}` (--{name.replace('_', '-')} / UWBF_{name.upper()}): {exc}", file=sys.stderr)
    raise SystemExit(2)


def main(argv: list[str] | None = None) -> int:
    settings, _ = load_settings(FollowerSettings, SERVICE, argv)
    config = build_config(settings)
    try:
        core = FollowerCore(config, settings.controller, settings.auto_start, command_id_base=int(time.time() * 1000) % 2**31)
    except ValueError as exc:  # an unknown controller, or a calibration file that cannot be used
        _settings_error("controller" if "controller" in str(exc) else "set", exc)
    return run_service(SERVICE, settings, lambda ctx: run_loop(ctx, core))


class Inbox:
    """The follower's bounded inbox: the bus callbacks ``put``, the loop ``get``s in arrival order.

    ``LATEST_ONLY`` kinds (UWB, tick, peers) keep only their newest waiting item: a newer one replaces it in the
    order, newer by ``stamp`` for UWB (so a flood of stale samples cannot push a fresh one out), by arrival for
    the others; the loser is counted in ``dropped`` (ticks in ``ticks_merged``, peers wake-ups not at all: the
    PeerStates they announce are all kept). Every other kind keeps at most ``per_kind``
    waiting items, dropping (and counting) its oldest. Thread-safe.
    """

    LATEST_ONLY = ("uwb", "tick", "peers")
    STAMPED = ("uwb",)  # latest-only kinds compared by their ``stamp``

    def __init__(self, per_kind: int = 64) -> None:
        self.per_kind = per_kind
        self._q: deque = deque()  # entries [kind, value, alive]
        self._waiting: dict[str, deque] = {}  # kind -> its live entries, oldest first
        self._cond = threading.Condition()
        self._dead = 0
        self.dropped: Counter = Counter()
        self.ticks_merged = 0

    def put(self, kind: str, value: Any) -> None:
        with self._cond:
            mine = self._waiting.setdefault(kind, deque())
            if kind in self.STAMPED and mine and value.stamp < mine[-1][1].stamp:
                self.dropped[kind] += 1  # older than the one waiting: the waiting one stays
                return
            limit = 1 if kind in self.LATEST_ONLY else self.per_kind
            while len(mine) >= limit:
                old = mine.popleft()
                old[2] = False
                self._dead += 1
                if kind == "tick":
                    self.ticks_merged += 1
                elif kind != "peers":
                    self.dropped[kind] += 1
            entry = [kind, value, True]
            self._q.append(entry)
            mine.append(entry)
            if self._dead > 4 * self.per_kind:  # compact the dropped entries away
                self._q = deque(e for e in self._q if e[2])
                self._dead = 0
            self._cond.notify()

    def get(self, timeout_s: float) -> tuple[str, Any] | None:
        """The oldest waiting item, or None after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                while self._q:
                    e = self._q.popleft()
                    if not e[2]:
                        self._dead -= 1
                        continue
                    self._waiting[e[0]].popleft()
                    return e[0], e[1]
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)

    def __len__(self) -> int:
        with self._cond:
            return sum(len(d) for d in self._waiting.values())

    def dropped_counts(self) -> dict[str, int]:
        """A copy of ``dropped`` (the callbacks write it from other threads)."""
        with self._cond:
            return dict(self.dropped)


class PeerStates:
    """The other vehicles' latest VehicleState by name, written by the bus callback, taken by the loop (so a
    fleet's 50 Hz states cost the loop one hand-over per wake-up, not one inbox entry each). Thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._latest: dict[str, VehicleState] = {}

    def put(self, vehicle: str, msg: VehicleState) -> None:
        with self._lock:
            self._latest[vehicle] = msg

    def take(self) -> dict[str, VehicleState]:
        with self._lock:
            out, self._latest = self._latest, {}
        return out


CONTROLS_BEFORE_CLOCK = 8  # operator controls kept while a --clock sim follower has no clock yet (newest kept)


def run_loop(ctx: ServiceContext, core: FollowerCore) -> None:
    """Feeds the core from the bus until stopped (the service body)."""
    settings: FollowerSettings = ctx.settings
    inbox = Inbox()
    ctx.bus.subscribe("uwb/measurement", lambda r: inbox.put("uwb", r.msg), UwbMeasurement)
    ctx.bus.subscribe("vehicle/state", lambda r: inbox.put("state", r.msg), VehicleState)
    ctx.bus.subscribe("vehicle/event", lambda r: inbox.put("event", r.msg), VehicleEvent)
    ctx.bus.subscribe("follower/control", lambda r: inbox.put("control", r.msg), FollowerControl)
    peer_states = PeerStates()
    if settings.peers:
        own = settings.vehicle

        def on_peer(r) -> None:
            try:
                name = parse_key(r.key).vehicle
            except ValueError:  # a key outside the naming rules: not a vehicle of ours
                return
            if name is not None and name != own:
                peer_states.put(name, r.msg)
                inbox.put("peers", None)

        ctx.bus.subscribe(vehicle_key(ALL_VEHICLES, "vehicle/state"), on_peer, VehicleState)
    pub_setpoint = ctx.bus.publisher("vehicle/setpoint")
    pub_command = ctx.bus.publisher("vehicle/command")
    pub_status = ctx.bus.publisher("follower/status")
    warn = RateLimitedLog(ctx.log)
    lock = threading.Lock()
    handlers = {"uwb": core.on_uwb, "state": core.on_vehicle_state, "event": core.on_vehicle_event, "control": core.on_control}
    counters = {"inputs_processed": 0, "ticks": 0, "dropped_before_clock": 0, "controls_dropped_before_clock": 0, "peer_states": 0}
    early_controls: deque = deque()  # FollowerControl received before the clock started

    def handle_early_controls() -> None:
        while early_controls:
            out = core.on_control(early_controls.popleft(), ctx.now())
            counters["inputs_processed"] += 1
            _publish(ctx, out, pub_setpoint, pub_command, pub_status, warn)

    def ticker() -> None:
        for now in ctx.periodic(1.0 / settings.tick_hz):
            inbox.put("tick", now)
        inbox.put("stop", None)

    # the loop's first health: its subscriptions are declared (a tool that sees this may send)
    ctx.health.update(mode=core.mode, reason=core.reason, controls_queued=0, **counters)
    thread = threading.Thread(target=ticker, name="follower-tick", daemon=True)
    thread.start()
    ctx.log.info("controller %s, config %s, auto_start %s, peers %s", core.controller_name, core.config.name, core.auto_start, settings.peers)
    try:
        while not ctx.stop.is_set():
            item = inbox.get(0.2)
            if item is None:
                continue
            kind, value = item
            if kind == "stop":
                break
            with lock:
                if not ctx.clock.ready() and kind != "tick":
                    if kind == "control":  # an operator's request is never dropped silently: kept for the clock
                        if len(early_controls) >= CONTROLS_BEFORE_CLOCK:
                            early_controls.popleft()
                            counters["controls_dropped_before_clock"] += 1
                        early_controls.append(value)
                        ctx.log.info("control %s received before the clock started: handled once it does", value.action)
                    else:
                        counters["dropped_before_clock"] += 1  # no time base yet (sim clock not started)
                    ctx.health.update(controls_queued=len(early_controls), **counters)
                    continue
                handle_early_controls()
                if kind == "tick":
                    out = core.tick(value)
                    counters["ticks"] += 1
                elif kind == "peers":
                    now = ctx.now()
                    for name, msg in peer_states.take().items():
                        _publish(ctx, core.on_peer_state(name, msg, now), pub_setpoint, pub_command, pub_status, warn)
                    counters["peer_states"] += 1
                    continue
                else:
                    out = handlers[kind](value, ctx.now())
                    counters["inputs_processed"] += 1
                _publish(ctx, out, pub_setpoint, pub_command, pub_status, warn)
                ctx.health.update(
                    **core.health(), controls_queued=len(early_controls), inbox_dropped=inbox.dropped_counts(),
                    ticks_merged=inbox.ticks_merged, **counters,
                )
    finally:
        ctx.stop.set()
        thread.join(timeout=2.0)
        if core.streaming:
            ctx.log.warning(
                "stopping while commanding the vehicle (mode %s): the setpoint stream ends, PX4 applies its "
                "offboard-loss failsafe (COM_OF_LOSS_T, COM_OBL_RC_ACT)", core.mode,
            )


def _publish(ctx: ServiceContext, out: FollowerOutput, pub_setpoint, pub_command, pub_status, warn: RateLimitedLog) -> None:
    for kind, text in out.notes:
        if kind == "rejected":
            warn.warn(text.split(":", 1)[0], "%s", text)  # one rate limit per input kind (uwb, vehicle)
        else:
            ctx.log.info("%s", text)
    if out.setpoint is not None:
        pub_setpoint.put(out.setpoint)
    for cmd in out.commands:
        ctx.log.info("command %s (id %d)", cmd.action, cmd.id)
        pub_command.put(cmd)
    if out.status is not None:
        pub_status.put(out.status)
