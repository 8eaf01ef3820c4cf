"""`uwbf px4-gateway --mavlink URL`: the one owner of the MAVLink link to PX4.

Reads PX4's telemetry and publishes vehicle/state (30-50 Hz) and vehicle/event; forwards vehicle/setpoint
as SET_POSITION_TARGET_LOCAL_NED (each sample once, as it arrives: when the follower stops, the stream stops
and PX4's own offboard-loss failsafe acts), vehicle/command as COMMAND_LONG (retransmitted until acked),
vehicle/vision as ODOMETRY; checks the safety parameters at connect; relays a ground station
(``--forward udpout:HOST:14550``). Threads: one MAVLink reader per link, setpoints sent from the Zenoh
callback, the main loop for state, heartbeat, retries and parameter reads.
"""

from __future__ import annotations

import math
import os
import threading
import time
from typing import Annotated, Literal

os.environ.setdefault("MAVLINK20", "1")

import msgspec  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402
from pymavlink.dialects.v20.common import MAV_COMP_ID_ONBOARD_COMPUTER, MAV_TYPE_GCS  # noqa: E402  (Settings has a field `mavlink`)

from schemas.vehicle import VehicleEvent, VehicleSetpoint  # noqa: E402
from services.px4_gateway.commands import CommandTracker, Outcome, Pending  # noqa: E402
from services.px4_gateway.link import LinkUrl, open_link, parse_link_url  # noqa: E402
from services.px4_gateway.params import SAFETY_PARAMS, check_params, decode_param_value, param_id_str  # noqa: E402
from services.px4_gateway.refusals import RefusalReport, RefusalReporter  # noqa: E402
from services.px4_gateway.setpoints import SetpointLimits, check_setpoint, position_target_args  # noqa: E402
from services.px4_gateway.sim_truth import SimTruthAssembler  # noqa: E402
from services.px4_gateway.telemetry import TelemetryAssembler  # noqa: E402
from services.runtime import CommonSettings, RateLimitedLog, ServiceContext, load_settings, run_service  # noqa: E402

NAME = "px4-gateway"

Pos = Annotated[float, msgspec.Meta(gt=0)]


class Settings(CommonSettings, kw_only=True, forbid_unknown_fields=True):
    """The PX4 gateway: the one MAVLink link to the flight controller."""

    mavlink: Annotated[str, msgspec.Meta(description="flight-controller link: serial:DEV:BAUD, udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT")] = "udpin:0.0.0.0:14540"
    forward: Annotated[list[str], msgspec.Meta(description="ground-station links to relay, e.g. udpout:127.0.0.1:14550")] = []
    heartbeat_type: Annotated[int, msgspec.Meta(ge=0, le=255, description="MAV_TYPE of our HEARTBEAT (6 GCS: PX4 then sends STATUSTEXT)")] = MAV_TYPE_GCS
    system_id: Annotated[int, msgspec.Meta(ge=1, le=255)] = 245
    component_id: Annotated[int, msgspec.Meta(ge=1, le=255, description="191 MAV_COMP_ID_ONBOARD_COMPUTER")] = MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: Annotated[int, msgspec.Meta(ge=1, le=255)] = 1
    target_component: Annotated[int, msgspec.Meta(ge=0, le=255)] = 1
    state_rate_hz: Annotated[float, msgspec.Meta(ge=1.0, le=100.0, description="vehicle/state rate (Hz), also the requested position/attitude rate")] = 50.0
    request_rates: Annotated[bool, msgspec.Meta(description="send SET_MESSAGE_INTERVAL for the streams we need (HOME_POSITION included) and REQUEST_MESSAGE HOME_POSITION at connect")] = True
    link_timeout_s: Annotated[float, msgspec.Meta(gt=0, description="no HEARTBEAT for this long: link lost, state stale")] = 3.0
    reconnect_s: Annotated[float, msgspec.Meta(gt=0, description="pause between attempts to reopen a failed link (s)")] = 1.0
    environment: Annotated[Literal["indoor", "outdoor"], msgspec.Meta(description="for the parameter checks")] = "indoor"
    expect_vision: Annotated[bool | None, msgspec.Meta(description="external vision is the position source (default: indoor)")] = None
    check_params: Annotated[bool, msgspec.Meta(description="read and check the safety parameters at connect")] = True
    max_loss_timeout_s: Annotated[float, msgspec.Meta(gt=0, description="COM_OF_LOSS_T above this is warned about (s)")] = 2.0
    max_horizontal_speed_m_s: Pos = 3.0
    max_vertical_speed_m_s: Pos = 1.5
    max_distance_m: Annotated[float, msgspec.Meta(gt=0, description="max horizontal distance of a position setpoint from the origin (m)")] = 50.0
    min_altitude_m: Annotated[float, msgspec.Meta(description="min setpoint altitude -z (m)")] = 0.0
    max_altitude_m: Annotated[float, msgspec.Meta(gt=0, description="max setpoint altitude -z (m)")] = 10.0
    max_yaw_rate_rad_s: Pos = math.radians(200.0)
    max_setpoint_age_s: Annotated[float, msgspec.Meta(ge=0, description="refuse a setpoint older than this (s) by its stamp; 0: no check")] = 1.0
    command_retry_s: Pos = 1.0
    command_attempts: Annotated[int, msgspec.Meta(ge=1, le=20)] = 3
    ack_settle_s: Annotated[float, msgspec.Meta(ge=0, le=2, description="window after the first final ack in which a second ack replaces it (s)")] = 0.15
    sim_truth: Annotated[bool, msgspec.Meta(description="SIMULATION ONLY (PX4 SITL/SIH): ask for the simulator's ground truth (HIL_STATE_QUATERNION at state_rate_hz, and GPS_GLOBAL_ORIGIN) and publish it on vehicle/sim_truth in the estimate's local NED frame; a real vehicle has no ground truth: leave off")] = False

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, urls in (("mavlink", [self.mavlink]), ("forward", self.forward)):
            for u in urls:
                try:
                    parse_link_url(u)
                except ValueError as exc:
                    raise ValueError(f"{exc} - at `$.{name}`") from None
        if self.min_altitude_m >= self.max_altitude_m:
            raise ValueError("must be below max_altitude_m - at `$.min_altitude_m`")

    def limits(self) -> SetpointLimits:
        return SetpointLimits(self.max_horizontal_speed_m_s, self.max_vertical_speed_m_s, self.max_distance_m,
                              self.min_altitude_m, self.max_altitude_m, self.max_yaw_rate_rad_s)


class Link:
    """One pymavlink connection that can be reopened; writes are serialised by a lock."""

    def __init__(self, url: LinkUrl, sysid: int, compid: int, log) -> None:
        self.url = url
        self.sysid = sysid
        self.compid = compid
        self.log = log
        self.warn = RateLimitedLog(log)
        self.lock = threading.Lock()
        self.conn = None
        self.opens = 0
        self.write_errors = 0

    def open(self) -> bool:
        try:
            conn = open_link(self.url, self.sysid, self.compid)
        except Exception as exc:  # serial.SerialException, OSError ...
            self.warn.warn("open", "cannot open %s: %s (retrying)", self.url.mavutil_device(), exc)
            return False
        with self.lock:
            self.conn = conn
        self.opens += 1
        return True

    def close(self) -> None:
        with self.lock:
            conn, self.conn = self.conn, None
        if conn is not None:
            try:
                conn.close()
            except Exception:
                pass

    def send(self, name: str, *args) -> bool:
        """Calls ``conn.mav.<name>_send(*args)``; False if the link is down or the write failed."""
        with self.lock:
            if self.conn is None:
                return False
            try:
                getattr(self.conn.mav, name + "_send")(*args)
                return True
            except Exception:
                self.write_errors += 1
                return False

    def write_raw(self, buf: bytes) -> bool:
        with self.lock:
            if self.conn is None:
                return False
            try:
                self.conn.write(buf)
                return True
            except Exception:
                self.write_errors += 1
                return False

    def prune_udp_peers(self) -> None:
        """A UDP server link talks to the newest peer only (PX4 restarted on a new port)."""
        conn = self.conn
        clients = getattr(conn, "clients", None)
        if clients and len(clients) > 1:
            alive = getattr(conn, "clients_last_alive", {})
            newest = max(clients, key=lambda a: alive.get(a, 0.0))
            with self.lock:
                conn.clients = {newest}
                conn.clients_last_alive = {newest: alive.get(newest, 0.0)}


class Gateway:
    def __init__(self, ctx: ServiceContext) -> None:
        s: Settings = ctx.settings
        self.ctx = ctx
        self.s = s
        self.log = ctx.log
        self.warn = RateLimitedLog(ctx.log)
        self.limits = s.limits()
        self.expect_vision = s.environment == "indoor" if s.expect_vision is None else s.expect_vision
        self.fc = Link(parse_link_url(s.mavlink), s.system_id, s.component_id, ctx.log)
        self.gcs = [Link(parse_link_url(u), s.system_id, s.component_id, ctx.log) for u in s.forward]
        self.tel = TelemetryAssembler(target_system=s.target_system, link_timeout_s=s.link_timeout_s)
        self.tel_lock = threading.Lock()
        self.tracker = CommandTracker(retry_s=s.command_retry_s, attempts=s.command_attempts, settle_s=s.ack_settle_s)
        self.tracker_lock = threading.Lock()
        self.boot = time.monotonic()
        self.pub_state = ctx.bus.publisher("vehicle/state")
        self.pub_event = ctx.bus.publisher("vehicle/event")
        self.sim_truth = SimTruthAssembler() if s.sim_truth else None
        self.pub_sim_truth = ctx.bus.publisher("vehicle/sim_truth") if s.sim_truth else None
        self._origin_next = 0.0  # --sim-truth: when to ask for GPS_GLOBAL_ORIGIN again while it has not come
        self.counts = {"setpoints_forwarded": 0, "setpoints_refused": 0, "setpoints_no_link": 0, "commands": 0,
                       "command_sends": 0, "vision_forwarded": 0, "gcs_to_fc": 0, "fc_to_gcs": 0, "link_losses": 0,
                       "bad_data": 0}
        self.results: dict[str, int] = {}
        self.refusals = RefusalReporter(min_interval_s=1.0)
        self.refusals_lock = threading.Lock()
        self._connected_flag = threading.Event()
        self.params: dict[str, int | float | None] = {}
        self.param_warnings: list[str] = []
        self._param_state: dict | None = None
        self._checked_params: dict[str, int | float | None] | None = None
        self.last_state_pub = 0.0

    # --- small helpers -------------------------------------------------------------------------------------
    def boot_ms(self) -> int:
        return int((time.monotonic() - self.boot) * 1000) & 0xFFFFFFFF

    def event(self, **kw) -> None:
        kw.setdefault("stamp", max(0.0, self.ctx.now()))
        try:
            self.pub_event.put(VehicleEvent(**kw))
        except Exception as exc:
            self.warn.warn("event", "could not publish an event: %s", exc)

    # --- Zenoh callbacks -----------------------------------------------------------------------------------
    def on_setpoint(self, rec) -> None:
        sp: VehicleSetpoint = rec.msg
        reason = None
        if self.s.max_setpoint_age_s > 0:
            age = self.ctx.now() - sp.stamp
            if age > self.s.max_setpoint_age_s:
                reason = f"stale: stamp {age:.2f} s old > max {self.s.max_setpoint_age_s:.2f} s"
        if reason is None:
            reason = check_setpoint(sp, self.limits)
        if reason is not None:
            self.refuse(sp, reason)
            return
        if not self.fc.send("set_position_target_local_ned", self.boot_ms(), self.s.target_system, self.s.target_component,
                            *position_target_args(sp)):
            self.counts["setpoints_no_link"] += 1
            return
        self.counts["setpoints_forwarded"] += 1

    def refuse(self, sp: VehicleSetpoint, reason: str) -> None:
        self.counts["setpoints_refused"] += 1
        self.warn.warn("refused", "refused a setpoint from %s: %s", sp.source, reason)
        with self.refusals_lock:  # every refusal is counted; events at most 1/s, the held ones flushed later
            report = self.refusals.refused(time.monotonic(), reason)
        if report is not None:
            self.publish_refusal(report)

    def flush_refusals(self, mono: float) -> None:
        """The main loop's part: the refusals held since the last event once the burst is over."""
        with self.refusals_lock:
            report = self.refusals.flush(mono)
        if report is not None:
            self.publish_refusal(report)

    def publish_refusal(self, report: RefusalReport) -> None:
        self.event(kind="setpoint_refused", severity=4, text=report.text[:256])

    def on_command(self, rec) -> None:
        cmd = rec.msg
        self.counts["commands"] += 1
        with self.tracker_lock:
            pending, superseded = self.tracker.submit(time.monotonic(), cmd.action, command_id=cmd.id)
        for o in superseded:
            self.publish_outcome(o)
        self.log.info("command %d %s from %s", cmd.id, cmd.action, cmd.source)
        self.send_command(pending)

    def send_command(self, p: Pending) -> None:
        self.counts["command_sends"] += 1
        self.fc.send("command_long", self.s.target_system, self.s.target_component, p.mav_command, p.confirmation, *p.params)

    def publish_outcome(self, o: Outcome) -> None:
        self.results[o.result] = self.results.get(o.result, 0) + 1
        if o.command_id is None:
            return
        self.log.info("command %d %s: %s (acks %s) %s", o.command_id, o.action, o.result, list(o.acks), o.text)
        self.event(kind="command_result", command_id=o.command_id, action=o.action, result=o.result, text=o.text,
                   severity=6 if o.result == "accepted" else 4)

    def on_vision(self, rec) -> None:
        v = rec.msg
        nan = math.nan
        pose_cov = [0.0] * 21
        pose_cov[0], pose_cov[6], pose_cov[11] = v.position_variance_m2
        pose_cov[15], pose_cov[18], pose_cov[20] = v.angle_variance_rad2
        vel_cov = [nan] + [0.0] * 20
        ok = self.fc.send("odometry", int(v.stamp * 1e6), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                          v.x_m, v.y_m, v.z_m, list(v.q), nan, nan, nan, nan, nan, nan, pose_cov, vel_cov, v.reset_counter,
                          mavlink.MAV_ESTIMATOR_TYPE_VISION, 100)
        if ok:
            self.counts["vision_forwarded"] += 1

    # --- MAVLink reading ----------------------------------------------------------------------------------
    def reader(self) -> None:
        """The one reader of the flight-controller link; reopens it after a failure."""
        stop = self.ctx.stop
        while not stop.is_set():
            conn = self.fc.conn
            if conn is None:
                if not self.fc.open():
                    stop.wait(self.s.reconnect_s)
                    continue
                self.log.info("link %s open", self.fc.url.mavutil_device())
                conn = self.fc.conn
            try:
                msg = conn.recv_msg()
                if msg is None:
                    conn.select(0.05)
                    continue
            except Exception as exc:  # a serial port unplugged, a TCP peer gone
                self.warn.warn("link-error", "link %s failed: %s; reopening", self.fc.url.mavutil_device(), exc)
                self.fc.close()
                stop.wait(self.s.reconnect_s)
                continue
            self.fc.prune_udp_peers()
            self.handle(msg)

    def handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counts["bad_data"] += 1
            self.warn.warn("bad-data", "bad MAVLink data on the flight-controller link (%d so far)", self.counts["bad_data"])
            return
        if self.gcs:
            buf = msg.get_msgbuf()
            for g in self.gcs:
                if g.write_raw(buf):
                    self.counts["fc_to_gcs"] += 1
        now = self.ctx.now()
        with self.tel_lock:
            events = self.tel.on_message(msg, now)
        if kind == "COMMAND_ACK":
            tgt = getattr(msg, "target_system", 0)
            if tgt in (0, self.s.system_id):
                with self.tracker_lock:
                    self.tracker.on_ack(time.monotonic(), msg.command, msg.result)
        elif kind == "PARAM_VALUE":
            self.on_param_value(msg)
        elif self.sim_truth is not None and kind in ("HIL_STATE_QUATERNION", "GPS_GLOBAL_ORIGIN"):
            tp = self.sim_truth.on_message(msg, now)
            if kind == "GPS_GLOBAL_ORIGIN" and self.sim_truth.origins == 1:
                self.log.info("sim truth: the estimate's origin %s", self.sim_truth.health()["origin"])
            if tp is not None:
                self.pub_sim_truth.put(tp)
        for ev in events:
            if ev.kind == "status_text":
                with self.tracker_lock:
                    self.tracker.on_status_text(time.monotonic(), ev.text)
                self.log.info("PX4 [%d]: %s", ev.severity, ev.text)
            elif ev.kind == "mode_change":
                self.log.info("mode %s", ev.text)
            elif ev.kind == "link":
                self.log.info("link %s", ev.text)
                self._connected_flag.set()
            self.pub_event.put(ev)

    def gcs_reader(self, g: Link) -> None:
        """Relays a ground station's messages to the flight controller (the gateway stays the one link owner)."""
        stop = self.ctx.stop
        while not stop.is_set():
            if g.conn is None:
                if not g.open():
                    stop.wait(self.s.reconnect_s)
                    continue
            try:
                msg = g.conn.recv_msg()
                if msg is None:
                    g.conn.select(0.05)
                    continue
            except Exception as exc:
                self.warn.warn("gcs-error", "ground-station link %s failed: %s", g.url.mavutil_device(), exc)
                g.close()
                stop.wait(self.s.reconnect_s)
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            if self.fc.write_raw(msg.get_msgbuf()):
                self.counts["gcs_to_fc"] += 1

    # --- parameters ---------------------------------------------------------------------------------------
    def on_param_value(self, msg) -> None:
        name = param_id_str(msg.param_id)
        if name not in SAFETY_PARAMS:
            return
        value = decode_param_value(msg.param_value, msg.param_type)
        self.params[name] = value
        st = self._param_state
        if st is not None:
            st["missing"].discard(name)

    def start_param_check(self, mono: float) -> None:
        if not self.s.check_params:
            return
        self.params = {n: None for n in SAFETY_PARAMS}
        self._param_state = {"missing": set(SAFETY_PARAMS), "attempts": 0, "next": mono}
        self._checked_params = None

    def param_tick(self, mono: float) -> None:
        st = self._param_state
        if st is None:
            if self._checked_params is not None and self.params != self._checked_params:
                self.report_params()  # a watched parameter changed (e.g. set from the ground station)
            return
        if not st["missing"]:
            self._param_state = None
            self.report_params()
            return
        if mono < st["next"]:
            return
        if st["attempts"] >= 3:
            self._param_state = None
            self.report_params()
            return
        st["attempts"] += 1
        st["next"] = mono + 1.0
        for name in sorted(st["missing"]):
            self.fc.send("param_request_read", self.s.target_system, self.s.target_component, name.encode(), -1)

    def report_params(self) -> None:
        self._checked_params = dict(self.params)
        warnings = check_params(self.params, self.s.environment, self.expect_vision, self.s.max_loss_timeout_s)
        self.param_warnings = [t for _, t in warnings]
        self.log.info("parameters: %s", self.params)
        for name, text in warnings:
            self.log.warning("unsafe parameter: %s", text)
            self.event(kind="parameter", severity=4, text=text)
        if not warnings:
            self.event(kind="parameter", severity=6, text="parameters ok: " + ", ".join(f"{k}={v}" for k, v in self.params.items()))

    # --- connect-time requests ----------------------------------------------------------------------------
    def on_connected(self) -> None:
        mono = time.monotonic()
        if self.s.request_rates:
            period_us = 1e6 / self.s.state_rate_hz
            streams = ((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, period_us), (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, period_us),
                       (mavlink.MAVLINK_MSG_ID_ATTITUDE, period_us), (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200_000.0),
                       (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 200_000.0), (mavlink.MAVLINK_MSG_ID_HOME_POSITION, 1_000_000.0))
            for msg_id, interval_us in streams:
                self.fc.send("command_long", self.s.target_system, self.s.target_component, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                             float(msg_id), float(interval_us), 0.0, 0.0, 0.0, 0.0, 0.0)
            # the home position now (PX4 answers with HOME_POSITION if it has a global home; the 1 Hz stream
            # above then carries the new home set at arming)
            self.fc.send("command_long", self.s.target_system, self.s.target_component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                         float(mavlink.MAVLINK_MSG_ID_HOME_POSITION), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if self.sim_truth is not None:
            self.request_sim_truth()
        self.start_param_check(mono)

    def request_sim_truth(self) -> None:
        """--sim-truth: the simulator's ground truth at the state rate, and the estimator's origin (PX4 sends
        GPS_GLOBAL_ORIGIN on request and on an origin change: a 1 s interval costs nothing)."""
        s = self.s
        for msg_id, interval_us in ((mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 1e6 / s.state_rate_hz),
                                    (mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 1_000_000.0)):
            self.fc.send("command_long", s.target_system, s.target_component, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                         float(msg_id), float(interval_us), 0.0, 0.0, 0.0, 0.0, 0.0)
        self.fc.send("command_long", s.target_system, s.target_component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                     float(mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._origin_next = time.monotonic() + 2.0

    # --- main loop ----------------------------------------------------------------------------------------
    def run(self) -> None:
        s = self.s
        ctx = self.ctx
        if s.heartbeat_type != MAV_TYPE_GCS:
            self.log.warning("heartbeat_type %d is not MAV_TYPE_GCS (6): PX4 may send no STATUSTEXT on this link, so "
                             "command results will come without their reasons", s.heartbeat_type)
        self.log.info("link %s, setpoint limits %s, environment %s (vision expected: %s)", s.mavlink, self.limits,
                      s.environment, self.expect_vision)
        ctx.bus.subscribe("vehicle/setpoint", self.on_setpoint)
        ctx.bus.subscribe("vehicle/command", self.on_command)
        ctx.bus.subscribe("vehicle/vision", self.on_vision)
        threads = [threading.Thread(target=self.reader, name="mavlink-reader", daemon=True)]
        threads += [threading.Thread(target=self.gcs_reader, args=(g,), name=f"gcs-{i}", daemon=True) for i, g in enumerate(self.gcs)]
        for t in threads:
            t.start()
        next_hb = 0.0
        for now in ctx.periodic(1.0 / s.state_rate_hz):
            mono = time.monotonic()
            if mono >= next_hb:
                next_hb = mono + 1.0
                self.fc.send("heartbeat", s.heartbeat_type, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE)
            if self._connected_flag.is_set():
                self._connected_flag.clear()
                if self.tel.link_ok:
                    self.on_connected()
            with self.tel_lock:
                events = self.tel.check(now)
                state = self.tel.state(now)
                link_ok = self.tel.link_ok
            for ev in events:
                if ev.kind == "link":
                    self.counts["link_losses"] += 1
                    self.log.warning("link %s", ev.text)
                    with self.tracker_lock:
                        for o in self.tracker.cancel_all("link lost"):
                            self.publish_outcome(o)
                self.pub_event.put(ev)
            with self.tracker_lock:
                resend, done = self.tracker.poll(mono)
            for p in resend:
                self.send_command(p)
            for o in done:
                self.publish_outcome(o)
            self.param_tick(mono)
            self.flush_refusals(mono)
            st_ = self.sim_truth
            if st_ is not None and st_.origin is None and self.tel.link_ok and mono >= self._origin_next:
                self.request_sim_truth()  # PX4 has an origin only once its estimate has a global position
            if state is not None and (link_ok or mono - self.last_state_pub >= 1.0):
                self.last_state_pub = mono
                self.pub_state.put(state)
            self.update_health(now, state)
        for t in threads:
            t.join(timeout=1.0)
        self.fc.close()
        for g in self.gcs:
            g.close()

    def update_health(self, now: float, state) -> None:
        hb = self.tel.last_heartbeat
        h = self.ctx.health
        h.update(self.counts)
        h.update({
            "link": self.s.mavlink,
            "link_ok": self.tel.link_ok,
            "heartbeat_age_s": None if hb is None else round(now - hb, 3),
            "mode": self.tel.mode,
            "home": None if self.tel.home is None else [round(v, 3) for v in self.tel.home],
            "home_source": self.tel.home_source,
            "armed": self.tel.armed,
            "link_opens": self.fc.opens,
            "write_errors": self.fc.write_errors,
            "command_results": dict(self.results),
            "pending_commands": len(self.tracker.pending),
            "setpoint_refusals_reported": self.refusals.reported,
            "params": {k: v for k, v in self.params.items()},
            "param_warnings": list(self.param_warnings),
            "mavlink_received": dict(self.tel.counts),
            "sim_truth": None if self.sim_truth is None else self.sim_truth.health(),
        })


def main(argv: list[str] | None = None) -> int:
    settings, _ = load_settings(Settings, NAME, argv)
    return run_service(NAME, settings, lambda ctx: Gateway(ctx).run())


if __name__ == "__main__":
    raise SystemExit(main())
