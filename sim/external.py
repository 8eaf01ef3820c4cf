"""The world in *external vehicle* mode: the vehicle is a real PX4 (SITL, or with care a real one on the bench)
behind `uwbf px4-gateway`; the world simulates only the target and the sensors.

``uwbf sim --scenario S --px4 udpin:0.0.0.0:14540`` runs it (sim/launcher.py): router, this world
(``uwbf sim-world --external-vehicle``), ``uwbf px4-gateway --mavlink URL``, the follower with the scenario's
overrides, on the wall clock (1x: PX4 runs in real time). What the world does:

- it starts the scenario's target on the simulation's own start rule (t = 0 once the follower is alive, here
  also once the gateway has published a first vehicle/state) and moves it on the scenario's time;
- it synthesises the UWB measurements (uwb/measurement, 10 Hz) with the scenario's sensor model from the
  vehicle state the gateway publishes (PX4's estimate: position NED, attitude quaternion; the antenna sits
  ``antenna_height_m`` above it along body -z), and publishes that state as the mocap truth (truth/vehicle)
  and the target's truth (truth/target), 50 Hz;
- it publishes no vehicle/state, vehicle/event or command results of its own (PX4 and the gateway do), and
  the clock (uwbf/@sim/clock) only for progress and the end: every service runs on the wall clock, and every
  sample it publishes carries a wall-clock stamp, as the real drivers' do.

Without PX4's ground truth the "truth" is PX4's estimate, so the UWB geometry is the one the follower believes;
with the PX4 flight log (``--px4-ulog``, read with pyulog) the launcher also computes every metric against
PX4's own ground truth (``vehicle_local_position_groundtruth``), the log's time mapped onto the run's by
matching the log's estimate (``vehicle_local_position``) with the vehicle/state the gateway published.

``ExternalWorld`` is the pure core (scenario time in, samples out); ``body_external`` the service shell.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import msgspec
import numpy as np

from schemas import TruthPose, VehicleState
from sim.vehicle.ulog import UlogError, find_ulog, read_ulog_positions


class ExternalWorld:
    """Target and sensor of one scenario and seed around an external vehicle. Pure: ``on_state`` feeds the
    vehicle's published state, ``step()`` advances the scenario's time by ``dt_s`` and returns what is due.

    The target, the sensor and their random streams are exactly those of ``sim.world.World`` for the same
    scenario and seed (it builds one and keeps its target and sensor; its vehicle model is never stepped)."""

    def __init__(self, scenario, seed: int | None = None, dt_s: float = 0.01, state_period_s: float = 0.02, follower_cfg=None) -> None:
        from sim.world import World

        self._w = World(scenario, seed, dt_s=dt_s, state_period_s=state_period_s, follower_cfg=follower_cfg)
        self.scenario = scenario
        self.seed = self._w.seed
        self.dt_s = self._w.dt_s
        self._state_every = self._w._state_every
        self.uwb_every_steps = self._w.uwb_every_steps
        self.antenna_height_m = self._w.antenna_height_m
        self._yaw_only = self._w._yaw_only_attitude
        self.state: VehicleState | None = None
        self.state_t: float | None = None  # scenario time the newest state arrived at
        self.states = 0
        self.n = 0
        self.t = 0.0
        self.block = 0
        self.stale_blocks = 0  # UWB blocks made from a state older than ``stale_after_s``
        self.stale_after_s = 0.5

    @property
    def done(self) -> bool:
        return self.t >= self.scenario.duration_s - 1e-9

    @property
    def has_state(self) -> bool:
        return self.state is not None

    def on_state(self, state: VehicleState, t: float | None = None) -> None:
        """The newest vehicle/state (PX4's estimate, NED), arrived at scenario time ``t`` (default: now)."""
        self.state = state
        self.state_t = self.t if t is None else t
        self.states += 1

    def antenna_xyz(self) -> tuple[float, float, float]:
        """The antenna's position, NED (m): the vehicle's position raised by the antenna height along body -z."""
        from sim.world import quat_rotate_xyz

        s = self.state
        if self.antenna_height_m == 0.0:
            return s.x_m, s.y_m, s.z_m
        dx, dy, dz = quat_rotate_xyz(s.q, 0.0, 0.0, -self.antenna_height_m)
        return s.x_m + dx, s.y_m + dy, s.z_m + dz

    def step(self):
        """Advances by one dt; returns ``(t, truth_vehicle, truth_target, uwb_due, uwb)`` stamped with the
        scenario's time (truths every state period, None before the first vehicle state; the UWB block every
        block period: ``uwb`` None for a dropout or while there is no vehicle state yet)."""
        from services.geometry import quat_from_euler

        n = self.n = self.n + 1
        t = self.t = n * self.dt_s
        tv = tt = uwb = None
        due = False
        if n % self._state_every == 0:
            tt = self._w.target_truth(t)
            s = self.state
            if s is not None:
                tv = TruthPose(stamp=t, x_m=s.x_m, y_m=s.y_m, z_m=s.z_m, q=s.q, yaw_rad=s.yaw_rad, vx_m_s=s.vx_m_s,
                               vy_m_s=s.vy_m_s, vz_m_s=s.vz_m_s, body="vehicle")
        if n % self.uwb_every_steps == 0:
            self.block += 1
            due = True
            s = self.state
            if s is not None:
                if self.state_t is not None and t - self.state_t > self.stale_after_s:
                    self.stale_blocks += 1
                pos, _vel, yaw = self._w._target_pose(t)
                q = quat_from_euler(0.0, 0.0, float(s.yaw_rad)) if self._yaw_only else s.q
                uwb = self._w.sensor.measure(t, self.block, self.antenna_xyz(), q, pos, yaw)
        return t, tv, tt, due, uwb


def restamp(msg, stamp: float):
    """The sample with another stamp (scenario time -> wall clock)."""
    return msgspec.structs.replace(msg, stamp=stamp)


def body_external(ctx, sc) -> None:
    """`uwbf sim-world --external-vehicle`: the target and the sensors around the vehicle the gateway publishes,
    at 1x on the wall clock; the clock only marks progress and the end."""
    from schemas import SimClock
    from schemas.keys import SIM_CLOCK, alive_key
    from sim.world import follower_config
    from sim.lead import FollowerWatch

    s = ctx.settings
    if s.speed != 1.0:
        ctx.log.warning("an external vehicle runs at 1x on the wall clock; ignoring speed %g", s.speed)
    world = ExternalWorld(sc, s.seed, state_period_s=1.0 / s.state_rate_hz, follower_cfg=follower_config(sc))
    bus = ctx.bus
    p_clock = bus.publisher(SIM_CLOCK, block=True)
    p_uwb = bus.publisher("uwb/measurement", block=True)
    p_tv = bus.publisher("truth/vehicle", block=True)
    p_tt = bus.publisher("truth/target", block=True)
    lock = threading.Lock()
    latest: dict = {"state": None, "n": 0}

    def on_state(rec) -> None:
        with lock:
            latest["state"] = rec.msg
            latest["n"] += 1

    bus.subscribe("vehicle/state", on_state, VehicleState)
    watch = FollowerWatch()
    live_sub = ctx.session.liveliness().declare_subscriber(alive_key(s.vehicle, "follower"), watch.on_token, history=True)
    ctx.health.update({"scenario": sc.name, "seed": world.seed, "external_vehicle": True})
    seen = 0
    try:
        # the start rule: t = 0 once the follower is alive and the vehicle's first state is in (bounded wait)
        deadline = time.monotonic() + max(s.wait_follower_s, 0.0)
        while not ctx.stop.is_set() and time.monotonic() < deadline and not (watch.alive and latest["state"] is not None):
            p_clock.put(SimClock(stamp=0.0, speed=1.0, running=True))
            ctx.stop.wait(0.05)
        if latest["state"] is None:
            ctx.log.warning("no vehicle/state from the gateway yet; starting anyway (no UWB until it comes)")
        if not watch.alive:
            ctx.log.warning("no follower alive; starting anyway")
        wall0 = time.time()
        mono0 = time.monotonic()
        while not ctx.stop.is_set() and not world.done:
            ahead = mono0 + world.t + world.dt_s - time.monotonic()
            if ahead > 0.0005:
                ctx.stop.wait(ahead)
            with lock:
                st, n = latest["state"], latest["n"]
            if n != seen and st is not None:
                seen = n
                world.on_state(st)
            t, tv, tt, _due, uwb = world.step()
            stamp = wall0 + t
            if tt is not None:
                p_tt.put(restamp(tt, stamp))
            if tv is not None:
                p_tv.put(restamp(tv, stamp))
            if uwb is not None:
                p_uwb.put(restamp(uwb, stamp))
            if world.n % 10 == 0:
                p_clock.put(SimClock(stamp=t, speed=1.0, running=True))
                ctx.health.update({"t_s": round(t, 3), "states": world.states, "uwb_blocks": world.block, "stale_blocks": world.stale_blocks})
        if world.done:
            for _ in range(5):
                p_clock.put(SimClock(stamp=world.t, speed=1.0, running=False))
                time.sleep(0.02)
            ctx.log.info("scenario %s ended at t = %.2f s (external vehicle: %d states, %d UWB blocks, %d from a stale state)",
                         sc.name, world.t, world.states, world.block, world.stale_blocks)
    finally:
        try:
            live_sub.undeclare()
        except Exception:
            pass


# --------------------------------------------------------------------------------------------------------------
# PX4's flight log on the run's timeline: its ground truth for the metrics


def ulog_time_offset(log_t: np.ndarray, log_pos: np.ndarray, bus_t: np.ndarray, bus_pos: np.ndarray,
                     search_s: float | None = None, centre: float | None = None) -> tuple[float, float]:
    """The offset ``d`` (s) with bus time = log time + d that best matches the log's estimate to the estimate
    the gateway published (the same PX4 estimate, on two clocks): a coarse grid, then a fine one. Returns
    (d, RMS of the position difference at d, m). Raises UlogError when the two do not overlap."""
    if len(log_t) < 10 or len(bus_t) < 10:
        raise UlogError("too few samples to match the log with the run")
    # the coarse offset: align the starts (the log starts at PX4's boot or arming), search around it
    base = bus_t[0] - log_t[0] if centre is None else centre
    span = search_s if search_s is not None else max(bus_t[-1] - bus_t[0], log_t[-1] - log_t[0]) + 5.0
    sel = np.linspace(0, len(bus_t) - 1, min(len(bus_t), 600)).astype(int)
    bt, bp = bus_t[sel], bus_pos[sel]

    def cost(d: float) -> float:
        tl = bt - d
        ok = (tl >= log_t[0]) & (tl <= log_t[-1])
        if ok.sum() < max(10, 0.3 * len(bt)):
            return math.inf
        lp = np.column_stack([np.interp(tl[ok], log_t, log_pos[:, i]) for i in range(3)])
        return float(np.sqrt(np.mean(np.sum((lp - bp[ok]) ** 2, axis=1))))

    best = (math.inf, base)
    for step, half in ((0.5, span), (0.02, 1.0), (0.002, 0.05)):
        centre = best[1]
        for d in np.arange(centre - half, centre + half + step / 2, step):
            c = cost(float(d))
            if c < best[0]:
                best = (c, float(d))
    if not math.isfinite(best[0]):
        raise UlogError("the log and the run do not overlap in time (another flight's log?)")
    return best[1], best[0]


def ulog_time_map(log_t: np.ndarray, log_pos: np.ndarray, bus_t: np.ndarray, bus_pos: np.ndarray,
                  max_rate_error: float = 0.05) -> tuple[float, float, float]:
    """bus time = rate * log time + offset: PX4's lockstep clock need not run at the wall clock's rate (SITL ran
    at about 0.98x). From the best offset at rate 1 (``ulog_time_offset``), a search over the rate (pivoting
    about the run's middle, where that offset holds best) and the offset near it. Returns (rate, offset s,
    RMS of the position difference with that map, m)."""
    d0, r0 = ulog_time_offset(log_t, log_pos, bus_t, bus_pos)
    sel = np.linspace(0, len(bus_t) - 1, min(len(bus_t), 600)).astype(int)
    bt, bp = bus_t[sel], bus_pos[sel]

    def cost(rate: float, d: float) -> float:
        tl = (bt - d) / rate
        ok = (tl >= log_t[0]) & (tl <= log_t[-1])
        if ok.sum() < max(10, 0.3 * len(bt)):
            return math.inf
        lp = np.column_stack([np.interp(tl[ok], log_t, log_pos[:, i]) for i in range(3)])
        return float(np.sqrt(np.mean(np.sum((lp - bp[ok]) ** 2, axis=1))))

    tm = 0.5 * (bt[0] + bt[-1])
    best = (r0, 1.0, d0)
    for r_step, d_half, d_step in ((0.002, 0.6, 0.05), (0.0002, 0.06, 0.005)):
        r_c, d_c = best[1], best[2]
        lm = (tm - d_c) / r_c  # the log time matched to the run's middle
        for rate in np.arange(r_c - (max_rate_error if r_step > 0.001 else 0.003), r_c + (max_rate_error if r_step > 0.001 else 0.003) + r_step / 2, r_step):
            d_piv = tm - rate * lm
            for d in np.arange(d_piv - d_half, d_piv + d_half + d_step / 2, d_step):
                c = cost(float(rate), float(d))
                if c < best[0]:
                    best = (c, float(rate), float(d))
    return best[1], best[2], best[0]


def truth_traces_from_ulog(traces, path: str | Path):
    """``traces`` (on the run's timeline) with truth/vehicle replaced by PX4's ground truth from the ULog at
    ``path``; returns (traces, info: the offset, the match residual, the log's name)."""
    import dataclasses

    d = read_ulog_positions(path)
    if len(traces.vs_t) < 10:
        raise UlogError("the run recorded too few vehicle states to place the log on its timeline")
    rate, off, resid = ulog_time_map(d["estimate"]["t"], d["estimate"]["pos"], traces.vs_t, traces.vs_pos)
    if resid > 0.5:
        raise UlogError(f"{path}: its estimate does not match the run's vehicle/state (best {resid:.2f} m RMS): another flight's log?")
    tr = d["truth"]
    new = dataclasses.replace(traces, tv_t=rate * tr["t"] + off, tv_pos=tr["pos"], tv_yaw=tr["yaw"])
    return new, {"ulog": str(path), "time_offset_s": round(off, 4), "clock_rate": round(rate, 5), "match_rms_m": round(resid, 4)}


# --------------------------------------------------------------------------------------------------------------
# the launcher's --px4 branch (sim/launcher.py calls these)


def add_px4_arguments(p) -> None:
    """`uwbf sim --px4 URL [--px4-ulog PATH] [--px4-no-land]`."""
    p.add_argument("--px4", metavar="URL", default=None,
                   help="an external PX4 (SITL, or a real vehicle on the bench) on this MAVLink link, e.g. udpin:0.0.0.0:14540: "
                        "px4-gateway on it, the world simulates only the target and the UWB (1x wall clock; docs/px4-sitl.md)")
    p.add_argument("--px4-ulog", metavar="PATH", default=None,
                   help="with --px4: PX4's flight log (a .ulg, or the log folder: its newest log of this run) for metrics against PX4's ground truth")
    p.add_argument("--px4-no-land", action="store_true",
                   help="with --px4: leave the vehicle as it is at the end (default: land it and wait for the disarm before stopping)")


def check_px4_args(args) -> str | None:
    """The reason the --px4 flags cannot work (a one-line message for exit 2), or None."""
    from services.px4_gateway.link import parse_link_url

    if args.px4 is None:
        if args.px4_ulog is not None or args.px4_no_land:
            return "--px4-ulog and --px4-no-land need --px4 URL"
        return None
    try:
        parse_link_url(args.px4)
    except ValueError as exc:
        return f"setting `px4` (--px4): {exc}"
    if args.devices or args.attach:
        return "--px4 cannot go with --devices or --attach (the vehicle is the external PX4)"
    if args.px4_ulog is not None:
        p = Path(args.px4_ulog)
        if not p.exists():
            return f"setting `px4_ulog` (--px4-ulog): {p}: no such file or folder"
        import importlib.util

        if importlib.util.find_spec("pyulog") is None:
            return "--px4-ulog needs pyulog: pip install -e '.[px4]'"
    return None


def px4_children_args(args, common: list[str], fol_args: list[str], world_args: list[str]) -> dict[str, list[str]]:
    """The uwbf arguments of the processes of a --px4 run: sim-world (external vehicle), px4-gateway, follower
    (all on the wall clock)."""
    fol = [a for a in fol_args if a not in ("--clock", "sim")] if "--clock" in fol_args else list(fol_args)
    # the world gives no vehicle/vision: the gateway is not to expect it (PX4 SITL flies on its simulated GPS)
    return {
        "sim-world": [*world_args, "--external-vehicle"],
        "px4-gateway": ["px4-gateway", *common, "--mavlink", args.px4, "--expect-vision", "false"],
        "follower": fol,
    }


def land_external(bus, rec, stop: threading.Event, timeout_s: float = 60.0, log=None) -> str:
    """At the end of a --px4 run: ask the follower to land (follower/control land) and wait until the vehicle
    reports disarmed (or ``timeout_s``). Returns what happened ("disarmed", "timeout: ...")."""
    from schemas import FollowerControl

    def say(msg: str) -> None:
        if log is not None:
            log(msg)

    start = time.monotonic()
    n0 = len(rec.state)
    pub = bus.publisher("follower/control", FollowerControl)
    last_sent = -10.0
    while not stop.is_set() and time.monotonic() - start < timeout_s:
        if time.monotonic() - last_sent > 2.0:
            pub.put(FollowerControl(stamp=time.time(), action="land", source="uwbf sim --px4"))  # the wall clock, as the follower
            last_sent = time.monotonic()
        states = rec.state[n0:]
        if states and not states[-1].armed and states[-1].landed_state in ("on_ground", "undefined"):
            say(f"uwbf sim: the vehicle landed and disarmed {time.monotonic() - start:.1f} s after the end")
            return "disarmed"
        stop.wait(0.2)
    last = rec.state[-1] if rec.state else None
    what = f"timeout: still {'armed' if last is not None and last.armed else 'unknown'} after {timeout_s:.0f} s"
    say(f"uwbf sim: the vehicle did not disarm after the land request ({what}); it is PX4's now")
    return what


TRUTH_KEYS = ("range_err_rms_m", "range_err_max_m", "height_err_rms_m", "min_separation_m", "aoa_within_15deg_frac",
              "loc_err_rms_m", "rel_err_rms_m", "follow_start_s")


def px4_truth_metrics(args, traces, spec, run_start_wall: float, end: str | None) -> dict:
    """metrics.json's "px4" entry of a --px4 run: the link, how the vehicle ended and, with --px4-ulog, the
    metrics against PX4's own ground truth (or why they could not be computed). Prints a short line."""
    import sys

    from sim.evaluate.metrics import compute_metrics

    out: dict = {"link": args.px4, "end": end or ("left as it was (--px4-no-land)" if args.px4_no_land else "not reached")}
    if args.px4_ulog is not None:
        try:
            path = find_ulog(args.px4_ulog, newer_than=None if Path(args.px4_ulog).is_file() else run_start_wall - 5.0)
            tr, info = truth_traces_from_ulog(traces, path)
            m = compute_metrics(tr, spec)
            out["ulog"] = info
            out["truth_metrics"] = {k: m.get(k) for k in TRUTH_KEYS}
            # PX4's estimate error (estimate - truth) over the follow, NED
            t0 = m.get("follow_start_s")
            sel = traces.vs_t >= (t0 if t0 is not None else -math.inf)
            if sel.any():
                tp = np.column_stack([np.interp(traces.vs_t[sel], tr.tv_t, tr.tv_pos[:, i]) for i in range(3)])
                e = traces.vs_pos[sel] - tp
                out["estimate_error"] = {"horizontal_rms_m": float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))),
                                         "height_rms_m": float(np.sqrt(np.mean(e[:, 2] ** 2))), "height_mean_m": float(np.mean(-e[:, 2]))}
            print(f"uwbf sim: against PX4's ground truth ({path.name}, offset {info['time_offset_s']:.3f} s, match {info['match_rms_m']:.3f} m): "
                  + ", ".join(f"{k} {m[k]:.3f}" for k in ("range_err_rms_m", "height_err_rms_m", "min_separation_m") if m.get(k) is not None),
                  file=sys.stderr)
        except UlogError as exc:
            out["ulog_error"] = str(exc)
            print(f"uwbf sim: --px4-ulog: {exc}", file=sys.stderr)
    return {"px4": out}
