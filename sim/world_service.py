"""`uwbf sim-world`: the simulated world as a service, on the bus keys of the real drivers.

Publishes uwb/measurement (10 Hz), vehicle/state, truth/vehicle, truth/target (50 Hz), vehicle/event and
uwbf/@sim/clock (every 0.01 s step, 100 Hz of sim time); consumes vehicle/setpoint and vehicle/command
(each command's result goes out as vehicle/event kind command_result with the command's id). With
``--vehicles N`` (bus level) it simulates uav1..uavN (sim/fleet.py: each its own target, displaced east by
``--vehicle-spacing-m``, in one world NED frame) on one clock, each on its own vehicle's keys; the lead bound
below then waits for every vehicle's follower.

Every sample of the world is published with Zenoh's BLOCK congestion control: under load the world slows
down rather than dropping UWB blocks or states (which would make a follower hover for "stale" data that
exists only because of the host's load). Pacing: ``--speed K`` runs the world K times faster than real time (0: as fast as the lead allows); every
other service runs on ``--clock sim``. So that the world never outruns them it keeps a *bounded lead*: once
a follower is *known* (its liveliness token is held AND it has published since that token appeared), the
world does not step beyond ``max_lead_s`` (0.15 s) past the stamp of its latest follower/status (the
follower publishes one on every 10 Hz tick of sim time, so the bound must exceed 0.1 s). A bounded lead
rather than a strict lockstep: the follower needs no extra protocol (it only follows the clock), messages
keep flowing as on hardware, and the world waits only when the follower really lags (a slow host, a GC
pause). The follower's time is the newest stamp of its status and setpoint samples; as those travel
best-effort, a lost sample could stall the world (the follower cannot tick before the clock passes its next
tick), so after 0.25 s of wall time without news the bound moves on by one tick, and while it waits the
world repeats its current clock sample every 0.1 s of wall time (a follower that missed it can still tick).
If the follower makes no progress for ``lead_timeout_s`` of wall time while its token is held, the world
goes on and warns (a hung follower must not freeze the simulation).

Joining and returning followers (issue 13.2): a follower whose token appears (a new process, or the same
one after a router restart: the world's session sees the token go and come back) is *not* waited for until
its first sample arrives; it takes up the clock where the world is (SimClockFollower starts from the first
clock sample it sees), publishes a status stamped with that time, and from then on paces the world. Its
time from before the token went away is forgotten, so the world never waits for a follower to "catch up"
through sim time it missed. With ``--wait-follower-s S`` the world holds t = 0 (publishing the clock) until a
follower is known (alive and its first status at t = 0 arrived), so the follower sees the scenario from its
start. The world stops at the scenario's duration and publishes SimClock running = false.
"""

from __future__ import annotations

import sys
import time
from typing import Annotated, Literal

import msgspec

from schemas import SimClock
from schemas.keys import SIM_CLOCK, alive_key
from services.runtime import Bus, CommonSettings, ServiceContext, load_settings, run_service
from sim.fleet import DEFAULT_SPACING_M, MAX_VEHICLES
from sim.lead import FollowerWatch
from sim.scenarios import ScenarioError

NAME = "sim-world"


class Settings(CommonSettings, kw_only=True):
    """The simulated world (vehicle, target, UWB) of one scenario."""

    scenario: Annotated[str, msgspec.Meta(description="scenario name or .toml path")] = "paper-sim"
    seed: Annotated[int, msgspec.Meta(ge=0, description="random seed (default: the scenario's)")] | None = None
    config: Annotated[str, msgspec.Meta(description="follower preset (antenna and tag heights); default: the scenario's")] | None = None
    sensor: Annotated[str, msgspec.Meta(description="sensor model or TOML file; default: the scenario's")] | None = None
    duration_s: Annotated[float, msgspec.Meta(gt=0, description="override the scenario's duration, s")] | None = None
    speed: Annotated[float, msgspec.Meta(ge=0.0, le=10000.0, description="times faster than real time (0: unpaced, lead-bound)")] = 1.0
    max_lead_s: Annotated[float, msgspec.Meta(gt=0.1, le=10.0, description="max sim time ahead of the latest follower/status, s")] = 0.15
    lead_timeout_s: Annotated[float, msgspec.Meta(gt=0.0, le=600.0, description="wall time to wait for a follower that makes no progress at all, s")] = 10.0
    lead_nudge_s: Annotated[float, msgspec.Meta(ge=0.0, le=60.0, description="wall time without news from the follower after which the bound moves on by one tick (0: never), s")] = 0.25
    wait_follower_s: Annotated[float, msgspec.Meta(ge=0.0, le=600.0, description="hold t=0 until a follower is alive, up to this wall time, s")] = 0.0
    state_rate_hz: Annotated[float, msgspec.Meta(gt=0.0, le=100.0, description="vehicle/state and truth rate, Hz of sim time")] = 50.0
    vehicles: Annotated[int, msgspec.Meta(ge=1, le=MAX_VEHICLES, description="simulated vehicles: 1 (the `vehicle` setting's), or uav1..uavN each with its own target, on one clock (bus level only)")] = 1
    vehicle_spacing_m: Annotated[float, msgspec.Meta(gt=0.0, le=1000.0, description="with several vehicles: each vehicle and its target displaced this far east of the previous one, m")] = DEFAULT_SPACING_M
    # --- device level (--devices): feed the emulators, the real drivers publish -------------------------------
    devices: Annotated[bool, msgspec.Meta(description="device level: feed a Qorvo pty, a MAVLink vehicle and a fake QTM server (1x wall clock)")] = False
    uwb_link: Annotated[str, msgspec.Meta(min_length=1, description="device level: path of the Qorvo pty's symlink")] = "/tmp/uwbf-ttyUWB"
    uwb_generation: Annotated[Literal["1.0", "1.1"], msgspec.Meta(description="device level: Qorvo firmware generation")] = "1.0"
    mavlink: Annotated[str, msgspec.Meta(description="device level: MAVLink vehicle link (the gateway listens on the other end)")] = "udpout:127.0.0.1:14540"
    qtm_port: Annotated[int, msgspec.Meta(ge=1, le=65535, description="device level: fake QTM RT server port")] = 22223
    qtm_lab_frame: Annotated[Literal["zup", "zdown"], msgspec.Meta(description="device level: the fake QTM's lab frame")] = "zup"
    devices_nice: Annotated[int, msgspec.Meta(ge=-20, le=0, description="device level: the niceness the world asks for, best effort (the emulated hardware must not be starved by the software it serves; 0: leave it)")] = -10
    # --- external vehicle (uwbf sim --px4): a real PX4 behind px4-gateway; the world simulates target and sensors -----
    external_vehicle: Annotated[bool, msgspec.Meta(description="external vehicle: no vehicle model; UWB and truth from the vehicle/state the gateway publishes (1x wall clock, sim/external.py)")] = False


class VehicleLink:
    """One simulated vehicle's world on the bus: its publishers, its setpoint and command queues, and the
    liveliness and time of its follower."""

    def __init__(self, ctx: ServiceContext, name: str, world, nudge_s: float) -> None:
        self.name = name
        self.world = world
        self.bus = ctx.bus if name == ctx.bus.vehicle else Bus(ctx.session, name, ctx.bus.fmt, ctx.log)
        self.p_uwb = self.bus.publisher("uwb/measurement", block=True)
        self.p_state = self.bus.publisher("vehicle/state", block=True)
        self.p_event = self.bus.publisher("vehicle/event", block=True)
        self.p_tv = self.bus.publisher("truth/vehicle", block=True)
        self.p_tt = self.bus.publisher("truth/target", block=True)
        self.q_sp = self.bus.queue("vehicle/setpoint", maxlen=100)
        self.q_cmd = self.bus.queue("vehicle/command", maxlen=100)
        self.watch = FollowerWatch(nudge_s=nudge_s)
        self.bus.subscribe("follower/status", self.watch.on_stamp)
        self.bus.subscribe("vehicle/setpoint", self.watch.on_stamp)
        self._live_sub = ctx.session.liveliness().declare_subscriber(alive_key(name, "follower"), self.watch.on_token, history=True)
        self._own_bus = self.bus is not ctx.bus

    def take_inputs(self) -> None:
        """Commands (their results published) and setpoints that arrived since the last step."""
        for rec in self.q_cmd.drain():
            for ev in self.world.command(rec.msg):
                self.p_event.put(ev)
        for rec in self.q_sp.drain():
            self.world.apply_setpoint(rec.msg)

    def publish(self, out) -> None:
        """What one step of its world made due."""
        for ev in out.events:
            self.p_event.put(ev)
        if out.state is not None:
            self.p_state.put(out.state)
            self.p_tv.put(out.truth_vehicle)
            self.p_tt.put(out.truth_target)
        if out.uwb is not None:
            self.p_uwb.put(out.uwb)

    def close(self) -> None:
        try:
            self._live_sub.undeclare()
        except Exception:
            pass
        if self._own_bus:
            self.bus.close()


def make_worlds(sc, s: Settings, follower_cfg) -> list[tuple[str, object]]:
    """(vehicle name, World) of every simulated vehicle: one (the settings' vehicle) or a fleet uav1..uavN."""
    from sim.world import World

    if s.vehicles == 1:
        return [(s.vehicle, World(sc, s.seed, state_period_s=1.0 / s.state_rate_hz, follower_cfg=follower_cfg))]
    from sim.fleet import Fleet

    fleet = Fleet(sc, s.vehicles, s.seed, spacing_m=s.vehicle_spacing_m, state_period_s=1.0 / s.state_rate_hz, follower_cfg=follower_cfg)
    return list(zip(fleet.names, fleet.worlds))


def body(ctx: ServiceContext, sc) -> None:
    from sim.world import follower_config

    s: Settings = ctx.settings
    fcfg = follower_config(sc)
    worlds = make_worlds(sc, s, fcfg)
    if s.external_vehicle:
        from sim.external import body_external

        return body_external(ctx, sc)
    if s.devices:
        return body_devices(ctx, sc, worlds[0][1])
    p_clock = ctx.bus.publisher(SIM_CLOCK, block=True)
    links: list[VehicleLink] = []
    try:
        links += [VehicleLink(ctx, name, w, s.lead_nudge_s) for name, w in worlds]
        run_bus_level(ctx, sc, links, p_clock)
    finally:
        for link in links:
            link.close()


def run_bus_level(ctx: ServiceContext, sc, links: list[VehicleLink], p_clock) -> None:
    """The paced, lead-bound loop of every vehicle's world on one clock, until the scenario ends."""
    s: Settings = ctx.settings
    world = links[0].world  # every world steps together: the first one's time is the clock
    watches = [link.watch for link in links]
    ctx.health.update({"scenario": sc.name, "seed": world.seed, "speed": s.speed, **({"vehicles": [link.name for link in links]} if len(links) > 1 else {})})
    speed = s.speed
    p_clock.put(SimClock(stamp=0.0, speed=speed, running=True))
    if s.wait_follower_s > 0:
        deadline = time.monotonic() + s.wait_follower_s
        while not all(w.known for w in watches) and time.monotonic() < deadline and not ctx.stop.is_set():
            p_clock.put(SimClock(stamp=0.0, speed=speed, running=True))
            ctx.stop.wait(0.05)
        for link in links:
            if not link.watch.known:
                ctx.log.warning("no follower %s%s after %.1f s; starting anyway", "status" if link.watch.alive else "alive",
                                "" if len(links) == 1 else f" of {link.name}", s.wait_follower_s)
    wall0 = time.monotonic()
    sim0 = 0.0
    lead_waits = 0
    lead_gaveups = 0
    while not ctx.stop.is_set() and not world.done:
        for link in links:
            link.take_inputs()
        t_next = world.t + world.dt_s
        if speed > 0:
            due = wall0 + (t_next - sim0) / speed
            ahead = due - time.monotonic()
            if ahead > 0.001:
                ctx.stop.wait(ahead)
            elif ahead < -0.25:  # we fell behind (waited on a follower): re-anchor, do not rush
                wall0, sim0 = time.monotonic(), world.t
        for link in links:  # the lead bound waits for every follower
            watch = link.watch
            if not watch.allows(t_next, s.max_lead_s):
                lead_waits += 1
                t_now = world.t
                if not watch.wait_lead(t_next, s.max_lead_s, s.lead_timeout_s, ctx.stop,
                                       heartbeat=lambda: p_clock.put(SimClock(stamp=t_now, speed=speed, running=True))):
                    lead_gaveups += 1
                    ctx.bus.warn.warn("lead:" + link.name, "follower status%s lags more than %.2f s of sim time for %.1f s of wall time; going on",
                                      "" if len(links) == 1 else f" of {link.name}", s.max_lead_s, s.lead_timeout_s)
        if ctx.stop.is_set():
            break
        for link in links:
            link.publish(link.world.step())
        p_clock.put(SimClock(stamp=world.t, speed=speed, running=True))
        if world.n % 100 == 0:
            ctx.health.update({"t_s": round(world.t, 3), "lead_waits": lead_waits, "lead_nudges": sum(w.nudges for w in watches), "lead_gaveups": lead_gaveups,
                               "follower_known": all(w.known for w in watches), "follower_joins": sum(w.joins for w in watches),
                               "follower_leaves": sum(w.leaves for w in watches)})
    if world.done:
        for _ in range(5):
            p_clock.put(SimClock(stamp=world.t, speed=speed, running=False))
            time.sleep(0.02)
        ctx.log.info("scenario %s ended at t = %.2f s (%s, lead waits %d, nudges %d, gave up %d)", sc.name, world.t,
                     "1 vehicle" if len(links) == 1 else f"{len(links)} vehicles", lead_waits, sum(w.nudges for w in watches), lead_gaveups)


def raise_priority(nice: int, log) -> int:
    """Asks for niceness ``nice`` for the calling thread (and the threads it starts); returns the niceness it has.

    At device level the world is the physical world and the hardware: the real drivers stamp what it prints
    with the wall clock, so a world starved by other load (it fell up to 1 s behind the wall clock with a
    loaded host, issue 13.5) hands them late, bunched samples that no real device would, and the follower
    rightly hovers on them. Without the privilege (CAP_SYS_NICE) it stays as it is and says so."""
    import os

    current = os.getpriority(os.PRIO_PROCESS, 0)
    if nice >= current:
        return current
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError as exc:
        log.info("device level: cannot raise the world's priority to nice %d (%s); a loaded host may delay the devices", nice, exc.strerror)
        return current
    return os.getpriority(os.PRIO_PROCESS, 0)


def body_devices(ctx: ServiceContext, sc, world) -> None:
    """Device level: the world at 1x on the wall clock feeds the emulators; the real drivers publish."""
    from sim.devices.mavlink_vehicle import MavlinkVehicleEmulator
    from sim.devices.qorvo import QorvoEmulator
    from sim.devices.qtm_server import FakeQtmServer

    s: Settings = ctx.settings
    if s.speed != 1.0:
        ctx.log.warning("device level runs at 1x on the wall clock (real drivers read real ports); ignoring speed %g", s.speed)
    p_clock = ctx.bus.publisher(SIM_CLOCK, block=True)  # progress and the end only: services run on the wall clock
    niced = raise_priority(s.devices_nice, ctx.log)  # before the emulators' threads start: they inherit it
    watch = FollowerWatch()
    live_sub = ctx.session.liveliness().declare_subscriber(alive_key(s.vehicle, "follower"), watch.on_token, history=True)
    uwb = QorvoEmulator(s.uwb_link, s.uwb_generation).start()
    qtm = FakeQtmServer(port=s.qtm_port, lab_frame=s.qtm_lab_frame).start()
    mav = MavlinkVehicleEmulator(world.vehicle, connect=s.mavlink)
    ctx.health.update({"scenario": sc.name, "seed": world.seed, "devices": True, "uwb_link": s.uwb_link, "qtm_port": qtm.port, "nice": niced})
    fed = 0
    try:
        tv, tt = world.vehicle.truth(0.0), world.target_truth(0.0)
        qtm.update("drone", (tv.x_m, tv.y_m, tv.z_m), tv.q)
        qtm.update("target", (tt.x_m, tt.y_m, tt.z_m), tt.q)
        mav.service(0.0, events=[])
        if s.wait_follower_s > 0:
            deadline = time.monotonic() + s.wait_follower_s
            while not watch.alive and time.monotonic() < deadline and not ctx.stop.is_set():
                p_clock.put(SimClock(stamp=0.0, speed=1.0, running=True))
                ctx.stop.wait(0.05)
        wall0 = time.monotonic()
        max_lag_s, max_lag_at = 0.0, 0.0  # how far the world fell behind the wall clock (a starved process): late devices
        late_steps = 0
        while not ctx.stop.is_set() and not world.done:
            ahead = wall0 + world.t + world.dt_s - time.monotonic()
            if ahead > 0.0005:
                ctx.stop.wait(ahead)
            elif ahead < -0.05:
                late_steps += 1
                if -ahead > max_lag_s:
                    max_lag_s, max_lag_at = -ahead, world.t
            out = world.step()
            mav.service(out.t, events=out.events)
            if out.state is not None:
                v, g = out.truth_vehicle, out.truth_target
                qtm.update("drone", (v.x_m, v.y_m, v.z_m), v.q)
                qtm.update("target", (g.x_m, g.y_m, g.z_m), g.q)
            if out.uwb is not None and uwb.feed(out.uwb):
                fed += 1
            if world.n % 10 == 0:
                p_clock.put(SimClock(stamp=out.t, speed=1.0, running=True))
                ctx.health.update({"t_s": round(world.t, 3), "uwb_fed": fed, "max_lag_s": round(max_lag_s, 3), "late_steps": late_steps})
        if world.done:
            for _ in range(5):
                p_clock.put(SimClock(stamp=world.t, speed=1.0, running=False))
                time.sleep(0.02)
            ctx.log.info("scenario %s ended at t = %.2f s (device level, %d UWB reports printed; at most %.3f s behind the wall clock at t = %.2f s, %d steps over 0.05 s late; nice %d)",
                         sc.name, world.t, fed, max_lag_s, max_lag_at, late_steps, niced)
    finally:
        for closer in (mav.close, uwb.close, qtm.close, live_sub.undeclare):
            try:
                closer()
            except Exception:
                pass


def main(argv: list[str] | None = None) -> int:
    settings, _ns = load_settings(Settings, NAME, argv)
    from sim.evaluate import resolve

    if settings.vehicles > 1 and (settings.devices or settings.external_vehicle):
        print(f"uwbf {NAME}: setting `vehicles`: several vehicles run at bus level only (not with devices or external_vehicle)", file=sys.stderr)
        return 2
    try:
        sc = resolve(settings.scenario, config=settings.config, sensor=settings.sensor)
        if settings.duration_s is not None:
            sc = sc.with_overrides(duration_s=settings.duration_s)
        from sim.world import World, follower_config

        World(sc, settings.seed, follower_cfg=follower_config(sc))  # validates every table before any session opens
    except (ScenarioError, ValueError) as exc:
        print(f"uwbf {NAME}: setting `scenario`: {exc}", file=sys.stderr)
        return 2

    return run_service(NAME, settings, lambda ctx: body(ctx, sc))
