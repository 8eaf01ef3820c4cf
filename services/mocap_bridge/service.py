"""`uwbf mocap-bridge --qtm HOST`: Qualisys QTM (RT protocol, qtm-rt client) -> vision and truth samples.

Connects to QTM, reads the 6D body names, streams 6D frames and publishes, through the pure core
(services.mocap_bridge.core): vehicle/vision for the PX4 gateway (at most vision_rate_hz), truth/vehicle
and truth/target at the mocap rate, all in world NED / FRD. An untracked body gives no sample. When QTM goes
away (or stops sending frames for stale_s) the bridge reconnects with exponential backoff
(reconnect_min_s .. reconnect_max_s); the origin stays the one found first.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import time
from typing import Annotated, Literal

import msgspec

from services.mocap_bridge.core import MocapBridgeCore, parse_body_names
from services.runtime import CommonSettings, RateLimitedLog, ServiceContext, load_settings, run_service

NAME = "mocap-bridge"


class Settings(CommonSettings, kw_only=True):
    """The Qualisys (QTM RT) bridge."""

    qtm_host: Annotated[str, msgspec.Meta(min_length=1, description="QTM host (also --qtm)")] = "127.0.0.1"
    qtm_port: Annotated[int, msgspec.Meta(ge=1, le=65535, description="QTM RT port (little-endian)")] = 22223
    qtm_version: Annotated[str, msgspec.Meta(pattern=r"^1\.\d+$", description="RT protocol version to ask for")] = "1.25"
    qtm_rate_hz: Annotated[float, msgspec.Meta(gt=0, le=1000, description="ask QTM for this frame rate (Hz); unset: every frame")] | None = None
    drone_body: Annotated[str, msgspec.Meta(min_length=1, description="QTM 6D body name of the drone")] = "drone"
    target_body: Annotated[str, msgspec.Meta(description="QTM 6D body name of the target (empty: none)")] = "target"
    lab_frame: Annotated[Literal["zup", "zdown"], msgspec.Meta(description="QTM lab frame: zup (x east, y north, z up) or zdown (NED)")] = "zup"
    body_convention: Annotated[Literal["auto", "flu", "frd"], msgspec.Meta(description="body axes as defined in QTM (auto: flu for zup, frd for zdown)")] = "auto"
    origin: Annotated[Literal["first_pose", "fixed"], msgspec.Meta(description="world origin: the drone's first tracked position, or origin_x/y/z")] = "first_pose"
    origin_x_m: Annotated[float, msgspec.Meta(ge=-1e4, le=1e4, description="fixed origin, lab frame x (m)")] = 0.0
    origin_y_m: Annotated[float, msgspec.Meta(ge=-1e4, le=1e4, description="fixed origin, lab frame y (m)")] = 0.0
    origin_z_m: Annotated[float, msgspec.Meta(ge=-1e4, le=1e4, description="fixed origin, lab frame z (m)")] = 0.0
    vision_rate_hz: Annotated[float, msgspec.Meta(ge=1.0, le=200.0, description="maximum vehicle/vision rate (Hz; PX4 wants 30-50)")] = 50.0
    position_variance_m2: Annotated[float, msgspec.Meta(gt=0, le=100, description="vision position variance (m^2)")] = 1e-6
    angle_variance_rad2: Annotated[float, msgspec.Meta(gt=0, le=10, description="vision angle variance (rad^2)")] = 1e-4
    publish_truth: Annotated[bool, msgspec.Meta(description="publish truth/vehicle and truth/target")] = True
    publish_vision: Annotated[bool, msgspec.Meta(description="publish vehicle/vision")] = True
    connect_timeout_s: Annotated[float, msgspec.Meta(gt=0, le=60, description="QTM connect / command timeout (s)")] = 3.0
    reconnect_min_s: Annotated[float, msgspec.Meta(gt=0, le=60, description="first reconnect delay (s)")] = 0.5
    reconnect_max_s: Annotated[float, msgspec.Meta(gt=0, le=300, description="longest reconnect delay (s)")] = 5.0
    stale_s: Annotated[float, msgspec.Meta(gt=0, le=600, description="reconnect when no frame arrived for this long (s)")] = 3.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=f"uwbf {NAME}", description="the Qualisys (QTM RT) bridge")
    parser.add_argument("--qtm", dest="_s_qtm_host", default=None, metavar="HOST", help="QTM host (same as --qtm-host)")
    settings, _ = load_settings(Settings, NAME, argv, parser=parser)
    return run_service(NAME, settings, body)


def make_core(s: Settings) -> MocapBridgeCore:
    return MocapBridgeCore(
        drone_body=s.drone_body, target_body=s.target_body or None, lab_frame=s.lab_frame,
        body_convention=s.body_convention, origin=s.origin, origin_lab_m=(s.origin_x_m, s.origin_y_m, s.origin_z_m),
        vision_rate_hz=s.vision_rate_hz, position_variance_m2=s.position_variance_m2, angle_variance_rad2=s.angle_variance_rad2,
    )


def body(ctx: ServiceContext) -> None:
    asyncio.run(_bridge(ctx))


async def _sleep_or_stop(ctx: ServiceContext, seconds: float) -> bool:
    """Sleeps up to ``seconds``; False if the service is stopping."""
    end = time.monotonic() + seconds
    while not ctx.stop.is_set():
        left = end - time.monotonic()
        if left <= 0:
            return True
        await asyncio.sleep(min(0.05, left))
    return False


async def _bridge(ctx: ServiceContext) -> None:
    import qtm_rt  # the mocap extra; imported here so `uwbf --help` works without it

    s: Settings = ctx.settings
    core = make_core(s)
    warn = RateLimitedLog(ctx.log)
    logging.getLogger("qtm_rt").setLevel(logging.CRITICAL)  # it logs every refused connection as an error
    pubs = {}
    if s.publish_truth:
        pubs["truth/vehicle"] = ctx.bus.publisher("truth/vehicle")
        pubs["truth/target"] = ctx.bus.publisher("truth/target")
    if s.publish_vision:
        pubs["vehicle/vision"] = ctx.bus.publisher("vehicle/vision")
    health = ctx.health
    health.update(connected=False, connects=0, reconnects=0, qtm=f"{s.qtm_host}:{s.qtm_port}")
    frames = "allframes" if s.qtm_rate_hz is None else f"frequency:{s.qtm_rate_hz:g}"
    backoff = s.reconnect_min_s
    last_frame = [time.monotonic()]

    def on_packet(packet) -> None:
        last_frame[0] = time.monotonic()
        try:
            got = packet.get_6d()
            if got is None:
                warn.warn("no6d", "QTM frame without a 6D component (ignored)")
                return
            _, bodies = got
            rows = [((b[0].x, b[0].y, b[0].z), b[1].matrix) for b in bodies]
            samples = core.on_frame(ctx.now(), packet.timestamp / 1e6, rows)
        except Exception as exc:  # a malformed frame must not kill the bridge
            core.counts["bad_frames"] += 1
            warn.warn("badframe", "dropped a malformed QTM frame: %s (%d so far)", exc, core.counts["bad_frames"])
            return
        for topic, msg in samples:
            pub = pubs.get(topic)
            if pub is not None:
                pub.put(msg)
        health["counts"] = dict(core.counts)

    while not ctx.stop.is_set():
        lost = asyncio.Event()
        try:  # qtm-rt bounds its commands, not the TCP connect: bound both (an unreachable host hangs for minutes)
            conn = await asyncio.wait_for(
                qtm_rt.connect(s.qtm_host, port=s.qtm_port, version=s.qtm_version, timeout=s.connect_timeout_s,
                               on_disconnect=lambda exc: lost.set()),
                s.connect_timeout_s + 1.0)
        except (asyncio.TimeoutError, OSError):
            conn = None
        if conn is None:
            warn.warn("connect", "cannot connect to QTM at %s:%d; retrying (every %.1f s at most)", s.qtm_host, s.qtm_port, s.reconnect_max_s)
            if not await _sleep_or_stop(ctx, backoff):
                break
            backoff = min(2 * backoff, s.reconnect_max_s)
            continue
        health["connects"] += 1
        if health["connects"] > 1:
            health["reconnects"] += 1
        try:
            xml = await conn.get_parameters(parameters=["6d"])
            names = parse_body_names(xml)
            missing = core.set_body_names(names)
            if s.drone_body in missing:
                warn.warn("nodrone", "QTM has no 6D body %r (bodies: %s); retrying", s.drone_body, ", ".join(names) or "none")
                conn.disconnect()
                if not await _sleep_or_stop(ctx, backoff):
                    break
                backoff = min(2 * backoff, s.reconnect_max_s)
                continue
            if missing:
                warn.warn("notarget", "QTM has no 6D body %r (bodies: %s): no truth/target", missing[0], ", ".join(names))
            await conn.stream_frames(frames=frames, components=["6d"], on_packet=on_packet)
            ctx.log.info("streaming from QTM %s:%d (%s; bodies %s)", s.qtm_host, s.qtm_port, frames, ", ".join(names))
            health["connected"] = True
            backoff = s.reconnect_min_s
            last_frame[0] = time.monotonic()
            while not ctx.stop.is_set() and not lost.is_set():
                if time.monotonic() - last_frame[0] > s.stale_s:
                    warn.warn("stale", "no QTM frame for %.1f s: reconnecting", s.stale_s)
                    break
                await asyncio.sleep(0.05)
        except Exception as exc:  # QRTCommandException, timeouts, a closed transport, bad XML
            warn.warn("session", "QTM session failed: %s", exc)
        finally:
            health["connected"] = False
            if conn.has_transport():
                if ctx.stop.is_set():
                    try:
                        await asyncio.wait_for(conn.stream_frames_stop(), 1.0)
                    except Exception:
                        pass
                try:  # the transport may have closed meanwhile (qtm-rt then has none to close)
                    conn.disconnect()
                except (AttributeError, OSError):
                    pass
        if ctx.stop.is_set():
            break
        ctx.log.warning("QTM connection lost; reconnecting")
        if not await _sleep_or_stop(ctx, backoff):
            break
        backoff = min(2 * backoff, s.reconnect_max_s)
