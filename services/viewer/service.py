"""`uwbf viewer`: subscribes to every vehicle and logs to Rerun (3-D NED scene, the paper's plots, text log).

Sinks (any combination, at least one): ``--serve-web PORT`` (a gRPC server on ``--grpc-port`` plus the web
viewer on PORT, no browser is opened), ``--connect-viewer URL`` (a running viewer, e.g.
``rerun+http://127.0.0.1:9876/proxy``), ``--save FILE.rrd``, ``--spawn`` (the native viewer; needs a display).
Zenoh callbacks only gate (``rates``), decimate to ``display_hz`` by the samples' stamps (``decimate``) and queue
samples; one loop in this process logs them (logging never runs in a control loop).
"""

from __future__ import annotations

import queue
import sys
import threading
import time
import uuid
from typing import Annotated, Literal

import msgspec
import rerun as rr

from schemas.keys import ALL_VEHICLES, TOPIC_TYPES, alive_key, parse_key, vehicle_key
from services.runtime import CommonSettings, RateLimitedLog, ServiceContext, load_settings, run_service, stop_on_signals
from services.runtime.bus import Received
from services.runtime.logs import get_logger, setup_logging
from services.viewer.blueprint import make_blueprint
from services.viewer.decimate import DEFAULT_DISPLAY_HZ, Decimator
from services.viewer.links import DEFAULT_GRPC_PORT, DEFAULT_LINK_HOST, grpc_url, live_view_url
from services.viewer.rates import RateGate
from services.viewer.scene import DEFAULT_PLOT_BATCH_S, SceneLogger

Port = Annotated[int, msgspec.Meta(ge=1, le=65535)]

# topics the viewer shows (setpoints and vision poses are summarised by follower/status and vehicle/state)
SHOWN_TOPICS = [t for t in TOPIC_TYPES if t not in ("vehicle/setpoint", "vehicle/vision")]
PAUSE_S = 1.0  # wall time after which a stream that has not moved on has its held-back last sample logged


class ViewerSettings(CommonSettings, kw_only=True):
    """The Rerun live view of every vehicle."""

    serve_web: Annotated[Port | None, msgspec.Meta(description="serve the web viewer on this port (the usual one: 9090), plus a gRPC server on grpc_port")] = None
    grpc_port: Annotated[Port, msgspec.Meta(description="port of the gRPC server the web viewer reads from")] = DEFAULT_GRPC_PORT
    link_host: Annotated[str, msgspec.Meta(description="host name in the printed live-view link (the address the browser reaches this machine at)")] = DEFAULT_LINK_HOST
    grpc_public_url: Annotated[str | None, msgspec.Meta(description="gRPC URL the browser should use (default rerun+http://LINK_HOST:GRPC_PORT/proxy)")] = None
    connect_viewer: Annotated[str | None, msgspec.Meta(description="URL of a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy")] = None
    save: Annotated[str | None, msgspec.Meta(description="write the recording to this .rrd file")] = None
    spawn: Annotated[bool, msgspec.Meta(description="spawn the native Rerun viewer (needs a display)")] = False
    spawn_port: Port = 9877
    watch: Annotated[list[str], msgspec.Meta(description="vehicles to show (default: every vehicle)")] = []
    recording_id: Annotated[str | None, msgspec.Meta(description="Rerun recording id (default: random)")] = None
    trail_points: Annotated[int, msgspec.Meta(ge=2, le=100000, description="points kept per trail")] = 600
    trail_period_s: Annotated[float, msgspec.Meta(ge=0.0, le=60.0, description="sample time between trail updates, s")] = 0.2
    aoa_sign: Annotated[float, msgspec.Meta(ge=-1.0, le=1.0, description="UWB mounting sign used to draw the ray (+1 or -1)")] = 1.0
    aoa_offset_rad: Annotated[float, msgspec.Meta(ge=-3.15, le=3.15, description="UWB antenna yaw offset used to draw the ray, rad")] = 0.0
    queue_max: Annotated[int, msgspec.Meta(ge=10, le=10_000_000, description="samples queued before the oldest are dropped")] = 20000
    flush_period_s: Annotated[float, msgspec.Meta(gt=0.0, le=60.0, description="how often the sinks are flushed, s")] = 1.0
    stop_log_s: Annotated[float, msgspec.Meta(ge=0.0, le=60.0, description="on stop: wall time spent logging what is still queued before the recording is closed, s")] = 5.0
    plot_batch_s: Annotated[float, msgspec.Meta(ge=0.0, le=10.0, description="receive time over which plot values are gathered and sent as one column per plot, s (0: each value at once)")] = DEFAULT_PLOT_BATCH_S
    max_speed: Annotated[float, msgspec.Meta(gt=0.0, le=1000.0, description="fastest simulation speed-up the per-key wall-clock budget allows for (samples beyond the expected rates are dropped)")] = 20.0
    display_hz: Annotated[Annotated[float, msgspec.Meta(ge=0.0, le=1000.0)] | Literal["all"], msgspec.Meta(
        description="samples per second of sample time logged from each stream faster than this (vehicle state, truth); 0 or all: every sample")] = DEFAULT_DISPLAY_HZ

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.aoa_sign not in (-1.0, 1.0):
            raise ValueError("must be +1 or -1 - at `$.aoa_sign`")
        if self.serve_web is not None and self.serve_web == self.grpc_port:
            raise ValueError(f"the web viewer and the gRPC server cannot share port {self.grpc_port} - at `$.grpc_port`")


def open_recording(settings: ViewerSettings) -> rr.RecordingStream:
    """A recording stream with the sinks the settings ask for; raises ValueError naming the setting."""
    sinks: list = []
    if settings.save:
        sinks.append(rr.FileSink(settings.save))
    if settings.connect_viewer:
        if not settings.connect_viewer.startswith(("rerun://", "rerun+http://", "rerun+https://", "http://", "https://")):
            raise ValueError(f"setting `connect_viewer`: {settings.connect_viewer!r} is not a Rerun URL (rerun+http://HOST:PORT/proxy)")
        sinks.append(rr.GrpcSink(settings.connect_viewer))
    if settings.serve_web is not None:
        sinks.append(rr.GrpcServerSink(port=settings.grpc_port))
    if settings.spawn:
        rr.spawn(port=settings.spawn_port, connect=False)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{settings.spawn_port}/proxy"))
    if not sinks:
        raise ValueError("no sink: give --serve-web PORT, --connect-viewer URL, --save FILE.rrd or --spawn (settings `serve_web`, `connect_viewer`, `save`, `spawn`)")
    rec = rr.RecordingStream("uwb-follow", recording_id=settings.recording_id or str(uuid.uuid4()))
    rec.set_sinks(*sinks, default_blueprint=make_blueprint(settings.watch))
    if settings.serve_web is not None:
        rr.serve_web_viewer(web_port=settings.serve_web, open_browser=False, connect_to=stream_url(settings))
    return rec


def stream_url(settings: ViewerSettings) -> str:
    return settings.grpc_public_url or grpc_url(settings.link_host, settings.grpc_port)


def link(settings: ViewerSettings) -> str | None:
    """The live-view link (web viewer plus ``?url=`` of the stream), or None without --serve-web."""
    if settings.serve_web is None:
        return None
    return live_view_url(settings.link_host, settings.serve_web, stream_url(settings))


def flush(rec: rr.RecordingStream, timeout_s: float, warn: RateLimitedLog) -> bool:
    """Flushes the sinks; a sink that cannot keep up (a slow browser on the gRPC stream) is warned about, never
    fatal: Rerun keeps the data queued and sends it later."""
    try:
        rec.flush(timeout_sec=timeout_s)
        return True
    except RuntimeError as exc:
        warn.warn("flush", "a Rerun sink is not keeping up (%s); carrying on", exc)
        return False


def run_viewer(ctx: ServiceContext, rec: rr.RecordingStream) -> None:
    """Subscribes, then logs queued samples until stopped; flushes the sinks periodically and at the end."""
    settings: ViewerSettings = ctx.settings
    warn = RateLimitedLog(ctx.log)
    logger = SceneLogger(rec, settings.trail_points, settings.trail_period_s, settings.aoa_sign, settings.aoa_offset_rad, settings.plot_batch_s)
    samples: queue.Queue[tuple[Received, float]] = queue.Queue(maxsize=settings.queue_max)
    dropped = 0
    gate = RateGate(max_speed=settings.max_speed)
    decimator: Decimator[tuple[Received, float]] = Decimator(0.0 if settings.display_hz == "all" else settings.display_hz)
    gate_lock = threading.Lock()
    topics: dict[str, str] = {}

    def on_sample(r: Received) -> None:
        nonlocal dropped
        with gate_lock:
            topic = topics.get(r.key)
            if topic is None:
                try:
                    topic = parse_key(r.key).topic
                except ValueError:
                    topic = r.key
                topics[r.key] = topic
            stamp = float(r.msg.stamp)
            item = (r, time.time())
            if not gate.admit(r.key, topic, stamp, r.received_monotonic) or not decimator.offer(r.key, topic, stamp, item):
                return
        try:
            samples.put_nowait(item)
        except queue.Full:
            dropped += 1
            warn.warn("queue", "viewer queue full: dropped %d samples so far", dropped)

    vehicles = settings.watch or [ALL_VEHICLES]
    for v in vehicles:
        for topic in SHOWN_TOPICS:
            ctx.bus.subscribe(vehicle_key(v, topic), on_sample)
    token = ctx.session.liveliness().declare_token(alive_key(ctx.settings.vehicle, "viewer"))
    known: set[str] = set()
    last_flush = time.monotonic()

    def paused_pending(now_wall_s: float) -> list[tuple[Received, float]]:
        """The held-back last sample of each stream that has not moved on for PAUSE_S (a paused or ended flight)."""
        with gate_lock:
            keys = [k for k, (_, (_, wall)) in decimator.pending.items() if now_wall_s - wall >= PAUSE_S]
            return [got for k in keys if (got := decimator.take_pending(k)) is not None]

    def log_batch(batch: list[tuple[Received, float]]) -> None:
        for r, wall in batch:
            try:
                logger.log(r.key, r.msg, wall)
            except Exception as exc:  # a logging bug must not stop the view
                warn.warn("log:" + r.key, "could not log a sample on %s: %s", r.key, exc)
        if set(logger.vehicles) != known:
            known.update(logger.vehicles)
            rec.send_blueprint(make_blueprint(sorted(known)))
            ctx.log.info("showing vehicle(s) %s", ", ".join(sorted(known)))

    try:
        while not ctx.stop.is_set():
            try:
                batch = [samples.get(timeout=0.1)]
            except queue.Empty:
                batch = []
            if batch:
                batch += _drain(samples, 1999)
                log_batch(batch)
            if time.monotonic() - last_flush >= settings.flush_period_s:
                if paused := paused_pending(time.time()):
                    log_batch(paused)
                logger.flush_plots()
                ctx.health.update({"dropped": dropped, "over_rate": dict(gate.dropped), "decimated": decimator.decimated,
                                   **logger.stats.as_dict(), "vehicles": sorted(known)})
                flush(rec, 2.0, warn)
                last_flush = time.monotonic()
    finally:
        ctx.bus.close()  # no more callbacks; log what is still queued, for at most stop_log_s of wall time
        deadline = time.monotonic() + settings.stop_log_s
        while time.monotonic() < deadline and (rest := _drain(samples, 500)):
            log_batch(rest)
        if (left := len(_drain(samples))):
            ctx.log.warning("stopping: %d queued samples left out of the recording (logging them took over stop_log_s = %.1f s)", left, settings.stop_log_s)
        with gate_lock:
            last = decimator.take_all_pending()
        log_batch(last)  # each stream's last sample: the recording ends where the flight ended
        logger.flush_plots()
        flush(rec, 5.0, warn)
        try:
            token.undeclare()
        except Exception:
            pass


def _drain(q: queue.Queue, limit: int | None = None) -> list:
    """What is queued now (at most ``limit`` items), without waiting."""
    out: list = []
    while limit is None or len(out) < limit:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            break
    return out


def main(argv: list[str] | None = None) -> int:
    settings, _ = load_settings(ViewerSettings, "viewer", argv)
    setup_logging(settings.log_level)
    log = get_logger("viewer")
    # the web server is up before the bus loop starts: a SIGTERM in between (docker stop right after the start)
    # must stop the viewer as one during the loop does, not kill it
    stop, restore_signals = stop_on_signals()
    try:
        try:
            rec = open_recording(settings)
        except ValueError as exc:
            log.error("%s", exc)
            return 2
        except Exception as exc:  # a sink that cannot start (port in use, viewer binary missing)
            log.error("cannot start the Rerun sinks: %s", exc)
            return 1
        url = link(settings)
        if url is not None:
            log.info("web viewer on port %d, gRPC on %d", settings.serve_web, settings.grpc_port)
            sys.stdout.write(f"live view: {url}\n")
            sys.stdout.flush()
        try:
            return run_service("viewer", settings, lambda ctx: run_viewer(ctx, rec), claim=False, stop=stop)
        finally:
            try:
                rec.flush(timeout_sec=5.0)
                rec.disconnect()
            except Exception:
                pass
    finally:
        restore_signals()
