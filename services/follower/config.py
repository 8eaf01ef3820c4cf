"""FollowerConfig: the follower's control-law constants, mounting, safety limits and timings; presets.

Frames: world = local NED (origin at the take-off point), body FRD, yaw 0 north + clockwise. Heights are
metres above the NED origin (height = -z_ned). Presets live in ``services/follower/presets/<name>.toml``
(flat keys of FollowerConfig); ``paper-sim`` and ``paper-real`` reproduce the seed paper's two nodes.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

PRESETS_DIR = Path(__file__).resolve().parent / "presets"


def _m(description: str, **kw: Any) -> msgspec.Meta:
    return msgspec.Meta(description=description, **kw)


class FollowerConfig(msgspec.Struct, kw_only=True, frozen=True, forbid_unknown_fields=True):
    """Every constant of the follower. Units are in the names; see the field descriptions."""

    name: Annotated[str, _m("name of the configuration (preset name), shown in follower/status", max_length=64)] = "custom"
    # --- the paper's control law (Sec. II.A) ---------------------------------------------------------------
    following_distance_m: Annotated[float, _m("wanted planar range rho_w to the target, m", gt=0.0, le=50.0)] = 1.5
    flight_height_m: Annotated[float, _m("flight height z_w above the NED origin, m (z setpoint = -this)", gt=0.0, le=100.0)] = 2.0
    tag_height_m: Annotated[float, _m("height h_t of the target's tag above the ground, m", ge=-10.0, le=10.0)] = 0.0
    antenna_height_m: Annotated[float, _m("height h_d of the UWB antenna above the flight controller, m", ge=-2.0, le=2.0)] = 0.0
    kp: Annotated[float, _m("proportional gain K_p, (m/s)/m", ge=0.0, le=100.0)] = 1.5
    kd: Annotated[float, _m("derivative gain K_d, (m/s)/(m/s)", ge=0.0, le=100.0)] = 0.3
    ki: Annotated[float, _m("integral gain K_i, (m/s)/(m s)", ge=0.0, le=100.0)] = 0.6
    nominal_dt_s: Annotated[float, _m("loop period used for the integral term of the first sample (no previous stamp), s", gt=0.0, le=1.0)] = 0.1
    integral_latch_m: Annotated[float, _m("integral switched on the first time |d| <= this, m; null: always on", ge=0.0, le=10.0)] | None = None
    heading_every_n: Annotated[int, _m("use the AoA for the bearing every n-th control step (else theta = yaw); 1: every step", ge=1, le=100)] = 1
    # --- the uwbf law's own constants (controller uwbf only; null: the law's default, see controllers/uwbf.py) ---
    max_accel_m_s2: Annotated[float, _m("uwbf: limit on the change of the commanded horizontal velocity, m/s^2; null: 5", gt=0.0, le=100.0)] | None = None
    ff_gain: Annotated[float, _m("uwbf: feed-forward multiple of the tracked target velocity (> 1 makes up PX4's velocity deficit); null: 1", ge=0.0, le=3.0)] | None = None
    lead_s: Annotated[float, _m("uwbf: the stand-off point is taken from the target predicted this far ahead, s; null: 0", ge=0.0, le=2.0)] | None = None
    radial_ki: Annotated[float, _m("uwbf: integral gain on the range error along the line of sight, (m/s)/(m s); null: 0 (off)", ge=0.0, le=20.0)] | None = None
    behind_blend_m_s: Annotated[float, _m("uwbf: target speed at which the stand-off point is fully behind the target's velocity, m/s; 0: line of sight only; null: 4", ge=0.0, le=10.0)] | None = None
    radial_release_m: Annotated[float, _m("uwbf: when the measured planar range is this much inside the following distance, the radial integral's pull toward the target is dropped (a target that stops), m; null or 0: never", ge=0.0, le=10.0)] | None = None
    close_kp: Annotated[float, _m("uwbf: extra gain on the range error while the drone is inside the following distance (it backs off harder than it closes in), (m/s)/m; null or 0: none", ge=0.0, le=100.0)] | None = None
    observe_max_climb_m_s: Annotated[float, _m("uwbf: during the take-off, UWB samples taken while the vehicle climbs (or sinks) faster than this are not fed to the tracker, m/s; null or 0: every sample", ge=0.0, le=10.0)] | None = None
    radial_from_range: Annotated[float, _m("uwbf: weight of the measured planar range in the radial error (1: the measured range alone, 0: the tracker's range alone); null: 1", ge=0.0, le=1.0)] | None = None
    close_from_m: Annotated[float, _m("uwbf: close_kp acts on the part of the range error beyond this much inside the following distance, m (the ripple stays out of it); null: 0", ge=0.0, le=10.0)] | None = None
    close_lead_s: Annotated[float, _m("uwbf: close_kp judges the range predicted this far ahead by the closing speed (the drone's velocity minus the tracked target's, along the line of sight; only closing counts), s; null or 0: the range now", ge=0.0, le=5.0)] | None = None
    ff_tau_s: Annotated[float, _m("uwbf: low-pass time constant of the feed-forward (the tracked velocity is the estimate's noisiest part), s; null or 0: none", ge=0.0, le=10.0)] | None = None
    ff_caution: Annotated[float, _m("uwbf: the feed-forward is weighted s^2 / (s^2 + ff_caution x the tracked velocity's variance); null: 1", ge=0.0, le=1000.0)] | None = None
    ff_fade_m: Annotated[float, _m("uwbf: inside the following distance the feed-forward toward the target fades out over this distance, m (a target that stops: the drone stops sooner); null or 0: over the whole way to min_distance_m", ge=0.0, le=10.0)] | None = None
    behind_from_m_s: Annotated[float, _m("uwbf: the blend behind the target's velocity starts above this target speed, m/s; null: 0.3", ge=0.0, le=5.0)] | None = None
    # --- mounting of the UWB module -------------------------------------------------------------------------
    aoa_sign: Annotated[Literal[1, -1], _m("+1: module AoA is + clockwise like FRD yaw; -1: mounted upside down / mirrored")] = 1
    antenna_yaw_offset_rad: Annotated[float, _m("yaw of the antenna face relative to body x (FRD), rad, + clockwise", ge=-math.pi, le=math.pi)] = 0.0
    tag: Annotated[str, _m("tag (responder) address to follow; null: any tag", max_length=32)] | None = "0x0001"
    calibration_file: Annotated[str | None, _m("UWB calibration JSON written by `uwbf uwb characterize` (range bias and AoA correction); null: none")] = None
    # --- what the target tracker (uwbf controller) must know about the sensor ---------------------------------
    tracker_aoa_geometry: Annotated[Literal["array", "planar"], _m("how the AoA is formed: array = two-antenna baseline asin(cos(el) sin(az)) (real device); planar = horizontal azimuth atan2(dy, dx) - yaw (the paper's simulated sensor); null: array")] | None = None
    tracker_average_n: Annotated[int, _m("samples in the firmware's AoA moving average (PAVRG; 1: raw angles); null: 10 (the kit's default)", ge=1, le=64)] | None = None
    tracker_aoa_sigma_deg: Annotated[float, _m("std of the device's (averaged) AoA output the tracker assumes, deg; null: 6 (real device)", gt=0.0, le=45.0)] | None = None
    tracker_range_sigma_m: Annotated[float, _m("std of the white range noise the tracker assumes, m; null: 0.03", gt=0.0, le=5.0)] | None = None
    tracker_accel_psd_m2_s3: Annotated[float, _m("white-acceleration spectral density of the target motion model, m^2/s^3; null: 0.1", gt=0.0, le=100.0)] | None = None
    tracker_imm_high_factor: Annotated[float, _m("tracker IMM: the manoeuvre mode's acceleration-noise multiple of the constant-velocity mode; null: the controller's default (30)", ge=1.0, le=1000.0)] | None = None
    tracker_imm_p_enter: Annotated[float, _m("tracker IMM: per-sample probability of entering the manoeuvre mode; null: default (0.002)", gt=0.0, lt=1.0)] | None = None
    tracker_imm_p_leave: Annotated[float, _m("tracker IMM: per-sample probability of leaving the manoeuvre mode; null: default (0.3)", gt=0.0, lt=1.0)] | None = None
    tracker_height_sigma_m: Annotated[float, _m("tracker: std of the drone's height-estimate error (GPS/baro walk), m; the expected slant range includes it; null: 0 (a known height: mocap)", ge=0.0, le=5.0)] | None = None
    # --- safety ---------------------------------------------------------------------------------------------
    max_speed_m_s: Annotated[float, _m("maximum commanded horizontal speed, m/s (direction kept)", gt=0.0, le=20.0)] = 3.0
    max_yaw_rate_rad_s: Annotated[float, _m("maximum rate of change of the yaw setpoint, rad/s (below PX4 MC_YAWRATE_MAX 200 deg/s)", gt=0.0, le=20.0)] = 3.0
    min_distance_m: Annotated[float, _m("inside this planar range no velocity component toward the target is commanded, m", ge=0.0, le=50.0)] = 0.5
    peer_min_distance_m: Annotated[float, _m("horizontal separation kept to every other vehicle (drone-to-drone guard, follower setting `peers`), m", ge=0.0, le=50.0)] = 1.5
    geofence_radius_m: Annotated[float, _m("horizontal geofence radius around the take-off point, m", gt=0.0, le=10000.0)] = 30.0
    geofence_floor_m: Annotated[float, _m("minimum height once the take-off is done, m", ge=-10.0, le=1000.0)] = 0.1
    geofence_ceiling_m: Annotated[float, _m("maximum height, m", gt=0.0, le=1000.0)] = 10.0
    geofence_hover_s: Annotated[float, _m("after leaving the geofence: hover this long, then land, s", ge=0.0, le=60.0)] = 1.0
    low_battery_frac: Annotated[float, _m("land when VehicleState.battery_remaining_frac drops below this (0..1)", ge=0.0, le=1.0)] = 0.15
    max_range_m: Annotated[float, _m("a slant range above this is absurd and rejected, m", gt=0.0, le=1000.0)] = 100.0
    max_future_s: Annotated[float, _m("a sample stamped more than this after now is rejected, s", ge=0.0, le=60.0)] = 1.0
    # --- loss timings ---------------------------------------------------------------------------------------
    hover_after_s: Annotated[float, _m("hover when the latest valid UWB sample is older than this, s", gt=0.0, le=60.0)] = 0.5
    land_after_s: Annotated[float, _m("land when the latest valid UWB sample is older than this, s", gt=0.0, le=600.0)] = 3.0
    vehicle_stale_s: Annotated[float, _m("vehicle state older than this is stale (hover while flying), s", gt=0.0, le=60.0)] = 0.5
    # --- start-up and commands ------------------------------------------------------------------------------
    takeoff_tolerance_m: Annotated[float, _m("take-off done when |height - flight_height| <= this, m", gt=0.0, le=5.0)] = 0.05
    takeoff_timeout_s: Annotated[float, _m("land when the take-off height is not reached within this, s", gt=0.0, le=600.0)] = 30.0
    stream_before_offboard_s: Annotated[float, _m("stream setpoints this long before asking for offboard, s", ge=1.0, le=30.0)] = 1.0
    command_timeout_s: Annotated[float, _m("no final result on vehicle/event within this counts as a timeout, s", gt=0.0, le=60.0)] = 5.0
    command_retry_wait_s: Annotated[float, _m("wait after a denied / failed / timed-out command before trying again, s", ge=0.0, le=60.0)] = 1.0
    command_retries: Annotated[int, _m("retries of a denied command before giving up (and landing)", ge=0, le=20)] = 3

    def __post_init__(self) -> None:
        for f in self.__struct_fields__:
            v = getattr(self, f)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"config field `{f}` must be finite, got {v!r}")
        if self.geofence_ceiling_m <= self.geofence_floor_m:
            raise ValueError("config field `geofence_ceiling_m` must be above geofence_floor_m")
        if not self.geofence_floor_m < self.flight_height_m < self.geofence_ceiling_m:
            raise ValueError("config field `flight_height_m` must lie between geofence_floor_m and geofence_ceiling_m")
        if self.land_after_s <= self.hover_after_s:
            raise ValueError("config field `land_after_s` must be longer than hover_after_s")
        if self.min_distance_m >= self.following_distance_m:
            raise ValueError("config field `min_distance_m` must be below following_distance_m")

    def with_overrides(self, overrides: dict[str, Any]) -> "FollowerConfig":
        """A copy with ``overrides`` applied and validated (strings are converted: "1.5" -> 1.5).

        Raises ValueError naming the field for an unknown field or a bad value.
        """
        data = msgspec.structs.asdict(self)
        for k, v in overrides.items():
            if k not in data:
                raise ValueError(f"unknown config field `{k}` (known: {', '.join(sorted(data))})")
            data[k] = _coerce(v)
        return _convert(data, "overrides")


def _coerce(v: Any) -> Any:
    """Text from a command line: 'null'/'none' -> None, numbers stay text (msgspec converts them)."""
    if isinstance(v, str) and v.strip().lower() in ("null", "none"):
        return None
    return v


def _convert(data: dict[str, Any], origin: str) -> FollowerConfig:
    try:
        return msgspec.convert(data, FollowerConfig, strict=False)
    except msgspec.ValidationError as exc:
        text = str(exc)
        if " - at `$." in text:
            msg, _, where = text.rpartition(" - at `$.")
            field = where.rstrip("`").split("[")[0]
            raise ValueError(f"config field `{field}` ({origin}): {msg}") from None
        raise ValueError(f"config ({origin}): {text}") from None
    except ValueError as exc:
        raise ValueError(f"{exc} ({origin})") from None


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESETS_DIR.glob("*.toml"))


def load_preset(name_or_path: str) -> FollowerConfig:
    """A preset by name (``paper-sim``) or a TOML file by path; raises ValueError naming what is wrong."""
    path = Path(name_or_path)
    if name_or_path.endswith(".toml") or "/" in name_or_path:
        origin = str(path)
    else:
        path = PRESETS_DIR / f"{name_or_path}.toml"
        origin = f"preset {name_or_path!r}"
        if not path.is_file():
            raise ValueError(f"unknown follower config {name_or_path!r}: presets are {', '.join(preset_names())}, or give a .toml path")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise ValueError(f"cannot read follower config {origin}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"follower config {origin} is not valid TOML: {exc}") from None
    data.setdefault("name", path.stem)
    cal = data.get("calibration_file")
    if isinstance(cal, str) and not Path(cal).is_absolute() and (path.parent / cal).is_file():
        # a calibration named relative to its preset travels with it (installed package, any working directory)
        data["calibration_file"] = str(path.parent / cal)
    return _convert(data, origin)
