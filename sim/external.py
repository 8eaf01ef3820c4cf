"""The world in *external vehicle* mode: the vehicle is a real PX4 (SITL, or with care a real one on the bench)
behind `uwbf px4-gateway`; the world simulates only the target and the sensors.

``uwbf sim --scenario S --px4 udpin:0.0.0.0:14540`` runs it (sim/launcher.py): router, this world
(``uwbf sim-world --external-vehicle``), ``uwbf px4-gateway --mavlink URL``, the follower with the scenario's
overrides, on the wall clock (1x: PX4 runs in real time). What the world does:

- it starts the scenario's target on the simulation's own start rule (t = 0 once the follower is alive, here
  also once the gateway has published a first vehicle/state) and moves it on the scenario's time;
- it synthesises the UWB measurements (uwb/measurement, 10 Hz) with the scenario's sensor model from the
  vehicle's TRUE pose when the gateway publishes one (vehicle/sim_truth: PX4 SITL's SIH ground truth in the
  estimate's local NED frame, `px4-gateway --sim-truth`, which `uwbf sim --px4` turns on unless
  ``--px4-no-sim-truth``), else from the vehicle state the gateway publishes (PX4's estimate); position NED,
  attitude quaternion, the antenna ``antenna_height_m`` above it along body -z. It publishes that same pose as
  the mocap truth (truth/vehicle), so the metrics are against the truth in real time as the model's are, and
  the target's truth (truth/target), 50 Hz. A truth older than ``stale_after_s`` falls back to the estimate
  for that step (counted);
- it publishes no vehicle/state, vehicle/event or command results of its own (PX4 and the gateway do), and
  the clock (uwbf/@sim/clock) only for progress and the end: every service runs on the wall clock, and every
  sample it publishes carries a wall-clock stamp, as the real drivers' do.

Without PX4's ground truth on the link (a bench vehicle, ``--px4-no-sim-truth``) the "truth" is PX4's estimate,
so the UWB geometry is the one the follower believes; metrics.json's ``px4.truth_frame`` says which was used. With
the PX4 flight log (``--px4-ulog``, read with pyulog) the launcher also computes every metric against
PX4's own ground truth (``vehicle_local_position_groundtruth``), the log's time mapped onto the run's by
matching the log's estimate (``vehicle_local_position``) with the vehicle/state the gateway published.

``ExternalWorld`` is the pure core (scenario time in, samples out); ``body_external`` the service shell.
"""

from __future__ import annotations

import math
import re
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
        self.truth: TruthPose | None = None  # the newest vehicle/sim_truth (the true pose, the estimate's frame)
        self.truth_t: float | None = None
        self.truths = 0
        self.blocks_from_truth = 0  # UWB blocks measured from the true pose
        self.blocks_from_estimate = 0  # ... from the estimate (no truth, or a stale one)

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

    def on_truth(self, truth: TruthPose, t: float | None = None) -> None:
        """The newest vehicle/sim_truth (the simulator's true pose in the estimate's NED frame), arrived at ``t``."""
        self.truth = truth
        self.truth_t = self.t if t is None else t
        self.truths += 1

    def pose(self):
        """The pose the sensors see: the true one when a fresh truth is in, else the estimate (None before
        either). Returns (pose, "sim_truth" | "estimate") or (None, None)."""
        if self.truth is not None and self.truth_t is not None and self.t - self.truth_t <= self.stale_after_s:
            return self.truth, "sim_truth"
        if self.state is not None:
            return self.state, "estimate"
        return None, None

    @property
    def frame(self) -> str:
        """Which pose the UWB was measured from over the run: "sim_truth", "estimate" or "mixed"."""
        if self.blocks_from_truth and not self.blocks_from_estimate:
            return "sim_truth"
        return "mixed" if self.blocks_from_truth else "estimate"

    def antenna_xyz(self, s=None) -> tuple[float, float, float]:
        """The antenna's position, NED (m): the pose's position (default: the vehicle state) raised by the
        antenna height along body -z."""
        from sim.world import quat_rotate_xyz

        s = self.state if s is None else s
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
        s, frame = self.pose()
        if n % self._state_every == 0:
            tt = self._w.target_truth(t)
            if s is not None:
                tv = TruthPose(stamp=t, x_m=s.x_m, y_m=s.y_m, z_m=s.z_m, q=s.q, yaw_rad=s.yaw_rad, vx_m_s=s.vx_m_s,
                               vy_m_s=s.vy_m_s, vz_m_s=s.vz_m_s, body="vehicle" if frame == "estimate" else s.body or "vehicle")
        if n % self.uwb_every_steps == 0:
            self.block += 1
            due = True
            if s is not None:
                if frame == "estimate" and self.state_t is not None and t - self.state_t > self.stale_after_s:
                    self.stale_blocks += 1
                if frame == "sim_truth":
                    self.blocks_from_truth += 1
                else:
                    self.blocks_from_estimate += 1
                pos, _vel, yaw = self._w._target_pose(t)
                q = quat_from_euler(0.0, 0.0, float(s.yaw_rad)) if self._yaw_only else s.q
                uwb = self._w.sensor.measure(t, self.block, self.antenna_xyz(s), q, pos, yaw)
        return t, tv, tt, due, uwb


def restamp(msg, stamp: float):
    """The sample with another stamp (scenario time -> wall clock)."""
    return msgspec.structs.replace(msg, stamp=stamp)


TRUTH_WAIT_S = 3.0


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
    latest: dict = {"state": None, "n": 0, "truth": None, "nt": 0}

    def on_state(rec) -> None:
        with lock:
            latest["state"] = rec.msg
            latest["n"] += 1

    def on_truth(rec) -> None:
        with lock:
            latest["truth"] = rec.msg
            latest["nt"] += 1

    bus.subscribe("vehicle/state", on_state, VehicleState)
    bus.subscribe("vehicle/sim_truth", on_truth, TruthPose)
    watch = FollowerWatch()
    live_sub = ctx.session.liveliness().declare_subscriber(alive_key(s.vehicle, "follower"), watch.on_token, history=True)
    ctx.health.update({"scenario": sc.name, "seed": world.seed, "external_vehicle": True})
    seen = seen_t = 0
    try:
        # the start rule: t = 0 once the follower is alive and the vehicle's first state is in (bounded wait)
        # (and its ground truth, if the gateway gives one: up to TRUTH_WAIT_S after the first state, so the first
        # UWB block is measured from the true pose; a vehicle without one starts that much later)
        deadline = time.monotonic() + max(s.wait_follower_s, 0.0)
        first_state = None
        while not ctx.stop.is_set() and time.monotonic() < deadline:
            if latest["state"] is not None and first_state is None:
                first_state = time.monotonic()
            truth_in = latest["truth"] is not None or (first_state is not None and time.monotonic() - first_state > TRUTH_WAIT_S)
            if watch.alive and latest["state"] is not None and truth_in:
                break
            p_clock.put(SimClock(stamp=0.0, speed=1.0, running=True))
            ctx.stop.wait(0.05)
        if latest["state"] is None:
            ctx.log.warning("no vehicle/state from the gateway yet; starting anyway (no UWB until it comes)")
        elif latest["truth"] is None:
            ctx.log.info("no vehicle/sim_truth (the vehicle's ground truth) from the gateway: UWB and truth/vehicle from its estimate")
        if not watch.alive:
            ctx.log.warning("no follower alive; starting anyway")
        wall0 = time.time()
        mono0 = time.monotonic()
        while not ctx.stop.is_set() and not world.done:
            ahead = mono0 + world.t + world.dt_s - time.monotonic()
            if ahead > 0.0005:
                ctx.stop.wait(ahead)
            with lock:
                st, n, tr, nt = latest["state"], latest["n"], latest["truth"], latest["nt"]
            if n != seen and st is not None:
                seen = n
                world.on_state(st)
            if nt != seen_t and tr is not None:
                seen_t = nt
                world.on_truth(tr)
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
                ctx.health.update({"t_s": round(t, 3), "states": world.states, "uwb_blocks": world.block, "stale_blocks": world.stale_blocks,
                                   "sim_truths": world.truths, "blocks_from_truth": world.blocks_from_truth,
                                   "blocks_from_estimate": world.blocks_from_estimate})
        if world.done:
            for _ in range(5):
                p_clock.put(SimClock(stamp=world.t, speed=1.0, running=False))
                time.sleep(0.02)
            ctx.log.info("scenario %s ended at t = %.2f s (external vehicle: %d states, %d sim truths, %d UWB blocks: %d from the "
                         "true pose, %d from the estimate, %d from a stale state; frame %s)", sc.name, world.t, world.states,
                         world.truths, world.block, world.blocks_from_truth, world.blocks_from_estimate, world.stale_blocks, world.frame)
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
    # the truth in the estimate's frame (the one the follower flies in, as --sim-truth gives it live) when the log
    # has the global ground truth and the estimator's origin; else SIH's own local frame (its origin, not the estimate's)
    frame = "estimate" if "truth_estimate_frame" in d else "sih_local"
    tr = d["truth_estimate_frame"] if frame == "estimate" else d["truth"]
    new = dataclasses.replace(traces, tv_t=rate * tr["t"] + off, tv_pos=tr["pos"], tv_yaw=tr["yaw"])
    info = {"ulog": str(path), "time_offset_s": round(off, 4), "clock_rate": round(rate, 5), "match_rms_m": round(resid, 4),
            "truth_frame": frame}
    if frame == "estimate":
        # the two truths differ by the offset between SIH's origin and the estimator's (constant unless the origin resets)
        lt = d["truth"]
        p = np.column_stack([np.interp(tr["t"], lt["t"], lt["pos"][:, i]) for i in range(3)])
        diff = tr["pos"] - p
        info["origin_offset_m"] = [round(float(v), 3) for v in np.median(diff, axis=0)]
        info["origin_offset_spread_m"] = round(float(np.sqrt(np.mean(np.sum((diff - np.median(diff, axis=0)) ** 2, axis=1)))), 4)
    return new, info


# --------------------------------------------------------------------------------------------------------------
# the launcher's --px4 branch (sim/launcher.py calls these)


def add_px4_arguments(p) -> None:
    """`uwbf sim --px4 URL [--px4-ulog PATH] [--px4-no-land]`."""
    p.add_argument("--px4", metavar="URL", default=None,
                   help="an external PX4 (SITL, or a real vehicle on the bench) on this MAVLink link, e.g. udpin:0.0.0.0:14540: "
                        "px4-gateway on it, the world simulates only the target and the UWB (1x wall clock; docs/px4-sitl.md)")
    p.add_argument("--px4-ulog", metavar="PATH", default=None,
                   help="with --px4: PX4's flight log (a .ulg, or the log folder: its newest log of this run) for metrics against PX4's ground truth")
    p.add_argument("--px4-no-sim-truth", action="store_true",
                   help="with --px4: do not ask PX4 for its simulator's ground truth (default: ask, px4-gateway --sim-truth: a SITL "
                        "sends it and the UWB is measured from the true pose; a real vehicle on the bench has none: the estimate is used)")
    p.add_argument("--px4-no-land", action="store_true",
                   help="with --px4: leave the vehicle as it is at the end (default: land it and wait for the disarm before stopping)")


def check_px4_args(args) -> str | None:
    """The reason the --px4 flags cannot work (a one-line message for exit 2), or None."""
    from services.px4_gateway.link import parse_link_url

    if args.px4 is None:
        if args.px4_ulog is not None or args.px4_no_land or args.px4_no_sim_truth:
            return "--px4-ulog, --px4-no-sim-truth and --px4-no-land need --px4 URL"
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
        "px4-gateway": ["px4-gateway", *common, "--mavlink", args.px4, "--expect-vision", "false",
                        "--no-sim-truth" if args.px4_no_sim_truth else "--sim-truth"],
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


_FRAME_LINE = re.compile(r"(\d+) sim truths, (\d+) UWB blocks: (\d+) from the true pose, (\d+) from the estimate, .*frame (\w+)\)")


def world_frame(world_log: Path, asked: bool) -> dict:
    """Which pose the world measured the UWB from and published as truth/vehicle (its end-of-run log line):
    ``truth_frame`` "sim_truth" (PX4's ground truth), "estimate" or "mixed", and the block counts."""
    try:
        m = _FRAME_LINE.search(Path(world_log).read_text(errors="replace"))
    except OSError:
        m = None
    if m is None:
        return {"truth_frame": "unknown", "sim_truth_asked": asked}
    return {"truth_frame": m.group(5), "sim_truth_asked": asked, "sim_truth_samples": int(m.group(1)),
            "uwb_blocks": int(m.group(2)), "uwb_blocks_from_truth": int(m.group(3)), "uwb_blocks_from_estimate": int(m.group(4))}


def truth_agreement(live, log) -> dict | None:
    """The live truth/vehicle (vehicle/sim_truth) against the flight log's ground truth on the run's timeline:
    RMS and max of the 3-D position difference (m) where both exist; the log's truth is interpolated."""
    lt, lp = live.tv_t, live.tv_pos
    ok = (lt >= log.tv_t[0]) & (lt <= log.tv_t[-1]) if len(log.tv_t) > 1 else np.zeros(len(lt), bool)
    if ok.sum() < 10:
        return None
    p = np.column_stack([np.interp(lt[ok], log.tv_t, log.tv_pos[:, i]) for i in range(3)])
    d = np.linalg.norm(lp[ok] - p, axis=1)
    return {"rms_m": round(float(np.sqrt(np.mean(d ** 2))), 4), "max_m": round(float(d.max()), 4), "samples": int(ok.sum()),
            "mean_ned_m": [round(float(v), 4) for v in np.mean(lp[ok] - p, axis=0)]}


def estimate_error(traces, truth, spec, follow_start_s: float | None = None) -> dict | None:
    """PX4's estimate error (vehicle/state - the truth traces' truth/vehicle) over the follow, NED: horizontal
    and height RMS, mean height error (+: the estimate reads high). None without samples."""
    from sim.evaluate.metrics import compute_metrics

    t0 = follow_start_s if follow_start_s is not None else compute_metrics(truth, spec).get("follow_start_s")
    sel = traces.vs_t >= (t0 if t0 is not None else -math.inf)
    if not sel.any() or len(truth.tv_t) < 2:
        return None
    tp = np.column_stack([np.interp(traces.vs_t[sel], truth.tv_t, truth.tv_pos[:, i]) for i in range(3)])
    e = traces.vs_pos[sel] - tp
    return {"horizontal_rms_m": float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))),
            "height_rms_m": float(np.sqrt(np.mean(e[:, 2] ** 2))), "height_mean_m": float(np.mean(-e[:, 2]))}


def px4_truth_metrics(args, traces, spec, run_start_wall: float, end: str | None, world_log: Path | None = None) -> dict:
    """metrics.json's "px4" entry of a --px4 run: the link, how the vehicle ended, which frame the world's truth
    and UWB were in (``truth_frame``) and, with --px4-ulog, the metrics against PX4's own ground truth from its
    flight log (or why they could not be computed). Prints a short line."""
    import sys

    from sim.evaluate.metrics import compute_metrics

    out: dict = {"link": args.px4, "end": end or ("left as it was (--px4-no-land)" if args.px4_no_land else "not reached")}
    if world_log is not None:
        out.update(world_frame(world_log, asked=not args.px4_no_sim_truth))
        print(f"uwbf sim: truth/vehicle and the UWB from {'PX4' + chr(39) + 's ground truth (vehicle/sim_truth)' if out['truth_frame'] == 'sim_truth' else 'the ' + out['truth_frame'] + ' frame'}",
              file=sys.stderr)
    if out.get("truth_frame") == "sim_truth":
        # truth/vehicle was PX4's ground truth: its estimate error over the follow, live (the ULog gives it again)
        e = estimate_error(traces, traces, spec)
        if e is not None:
            out["estimate_error_live"] = e
    if args.px4_ulog is not None:
        try:
            path = find_ulog(args.px4_ulog, newer_than=None if Path(args.px4_ulog).is_file() else run_start_wall - 5.0)
            tr, info = truth_traces_from_ulog(traces, path)
            m = compute_metrics(tr, spec)
            out["ulog"] = info
            out["truth_metrics"] = {k: m.get(k) for k in TRUTH_KEYS}
            e = estimate_error(traces, tr, spec, m.get("follow_start_s"))
            if e is not None:
                out["estimate_error"] = e
            if out.get("truth_frame") == "sim_truth":
                # the live ground truth (gateway --sim-truth) against the log's, both in the estimate's frame
                out["ulog"]["live_truth_vs_log"] = truth_agreement(traces, tr)
            print(f"uwbf sim: against PX4's ground truth ({path.name}, offset {info['time_offset_s']:.3f} s, match {info['match_rms_m']:.3f} m): "
                  + ", ".join(f"{k} {m[k]:.3f}" for k in ("range_err_rms_m", "height_err_rms_m", "min_separation_m") if m.get(k) is not None),
                  file=sys.stderr)
        except UlogError as exc:
            out["ulog_error"] = str(exc)
            print(f"uwbf sim: --px4-ulog: {exc}", file=sys.stderr)
    return {"px4": out}
