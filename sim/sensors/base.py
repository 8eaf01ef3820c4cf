"""The UWB sensor template: geometry, working region, dropouts, block errors, quantization, tag orientation.

``measure(t, block, antenna_pos_ned, body_q, target_pos_ned, tag_yaw_rad)`` returns one ranging block's
``UwbMeasurement`` (or None: a dropout, the block never printed). Always the slant (3-D) range from the
antenna's position; the AoA in the antenna frame (0 ahead, + clockwise), read by a horizontal baseline as
asin(cos(el) sin(az)) with the body's attitude. A model implements ``_read_model_cfg`` (its own keys,
listed in ``MODEL_KEYS``), ``_range_m`` and ``_angle``.

Common cfg keys (the scenario's [sensor] table): tag ("0x0001"), dropout_rate, block_error_rate (each a
probability per block), antenna_yaw_offset_rad (antenna face vs body forward, + clockwise),
range_quantum_m (0.01), max_range_m (beyond: dropout), aoa_geometry ("3d" | "planar": the paper's
simulation read atan2(dy, dx) - yaw), working region (degraded_from_deg 75, degraded_sigma_gain 4: the
angle noise grows linearly to that multiple at 90 deg; behind the face the reading is the mirrored angle
with behind_sigma_deg noise and, with behind_chaos_prob, a uniform random angle), and the tag-orientation
term (orientation_bias_deg_per_rad, alias orientation_error_deg_per_rad, and orientation_sigma_deg_per_rad:
AoA bias and extra noise proportional to the angle between the tag's facing, tag_yaw +
tag_facing_offset_rad, and the line of sight to the antenna). Non-finite inputs (a bug upstream) give no
sample and are counted in ``counts["bad_input"]``, never an exception.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from schemas.uwb import UwbMeasurement
from services.geometry import wrap_pi
from sim.sensors.geometry import antenna_frame_xyz, azimuth_elevation, baseline_angle
from sim.targets.base import CfgReader

DEG = math.pi / 180.0
HALF_PI = math.pi / 2
# keys of the [sensor] table that belong to the world (block pacing, mounting), not to the model
WORLD_KEYS = ("tag_height_m", "rate_hz", "block_period_s", "antenna_height_m", "antenna_offset_m", "seed")
AOA_GEOMETRIES = ("3d", "planar")
DEFAULT_AOA_GEOMETRY = "3d"


class Geometry:
    """What one block sees: slant range (m), azimuth / elevation and the baseline angle (rad), antenna frame."""

    __slots__ = ("range_m", "az_rad", "el_rad", "aoa_rad", "behind", "off_facing_rad")

    def __init__(self, range_m: float, az_rad: float, el_rad: float, aoa_rad: float, off_facing_rad: float) -> None:
        self.range_m = range_m
        self.az_rad = az_rad
        self.el_rad = el_rad
        self.aoa_rad = aoa_rad
        self.behind = abs(az_rad) > HALF_PI
        self.off_facing_rad = off_facing_rad


class UwbSensorBase:
    """Template of every model. Stateful (models may average), random through the caller's ``rng``.

    A model sets ``model`` (its registry name), ``MODEL_KEYS`` (the cfg keys its ``_read_model_cfg`` reads:
    checked at construction) and implements the hooks below. ``ignored_keys``: the other models' keys the
    table held (set by ``build_uwb_sensor``, which drops them so that `--sensor MODEL` can swap the model).
    """

    model = "base"
    MODEL_KEYS: tuple[str, ...] = ()

    @classmethod
    def from_cfg(cls, cfg: dict[str, Any], rng: np.random.Generator) -> "UwbSensorBase":
        """The registry's constructor convention (as the targets'): the model of the [sensor] table ``cfg``."""
        return cls(cfg, rng)

    def __init__(self, cfg: dict[str, Any], rng: np.random.Generator) -> None:
        r = CfgReader(self.model, cfg, table="sensor", kind_key="model")
        self.rng = rng
        self.tag = r.str("tag", "0x0001")
        self.dropout_rate = r.rate("dropout_rate", 0.0)
        self.block_error_rate = r.rate("block_error_rate", 0.0)
        self.antenna_yaw_offset_rad = r.float("antenna_yaw_offset_rad", 0.0)
        self.range_quantum_m = r.float("range_quantum_m", 0.01, min_value=0.0)
        self.max_range_m = r.float("max_range_m", 100.0, positive=True)
        self.aoa_geometry = r.str("aoa_geometry", DEFAULT_AOA_GEOMETRY, choices=AOA_GEOMETRIES)
        self.degraded_from_rad = r.float("degraded_from_deg", 75.0, min_value=0.0) * DEG
        self.degraded_sigma_gain = r.float("degraded_sigma_gain", 4.0, min_value=1.0)
        self.behind_sigma_rad = r.float("behind_sigma_deg", 30.0, min_value=0.0) * DEG
        self.behind_chaos_prob = r.rate("behind_chaos_prob", 0.3)
        # orientation_error_deg_per_rad: another name of the bias slope (the wording)
        bias_key = "orientation_error_deg_per_rad" if "orientation_error_deg_per_rad" in cfg else "orientation_bias_deg_per_rad"
        if bias_key != "orientation_bias_deg_per_rad" and "orientation_bias_deg_per_rad" in cfg:
            raise ValueError("sensor.orientation_error_deg_per_rad: give it or orientation_bias_deg_per_rad, not both")
        self.orientation_bias_rad_per_rad = r.float(bias_key, 0.0) * DEG
        self.orientation_sigma_rad_per_rad = r.float("orientation_sigma_deg_per_rad", 0.0, min_value=0.0) * DEG
        self.tag_facing_offset_rad = r.float("tag_facing_offset_rad", math.pi)
        self.counts = {"blocks": 0, "dropouts": 0, "errors": 0, "ok": 0, "no_angle": 0, "bad_input": 0}
        common = set(r.used)
        self._read_model_cfg(r)
        read = r.used - common
        if read != set(self.MODEL_KEYS):
            raise TypeError(f"{type(self).__name__}.MODEL_KEYS {sorted(self.MODEL_KEYS)} differ from the keys it reads {sorted(read)}")
        self.ignored_keys: list[str] = []
        r.used.update(WORLD_KEYS)
        r.check_unknown()

    # --- model hooks ----------------------------------------------------------------------------------
    def _read_model_cfg(self, r: CfgReader) -> None:
        """Reads the model's own cfg keys."""

    def _range_m(self, g: Geometry) -> float:
        """The measured slant range (m) before quantization."""
        raise NotImplementedError

    def _angle(self, g: Geometry, extra_bias_rad: float, extra_sigma_rad: float) -> tuple[float | None, float | None]:
        """(AoA rad or None, PDoA rad or None) for this block, antenna frame."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forgets any state (moving averages)."""

    # --- the common path ------------------------------------------------------------------------------
    def geometry(self, antenna_pos_ned, body_q, target_pos_ned, tag_yaw_rad: float | None) -> Geometry:
        d = antenna_frame_xyz(antenna_pos_ned, body_q, target_pos_ned, self.antenna_yaw_offset_rad)
        rng_m = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        az, el = azimuth_elevation(d)
        if self.aoa_geometry == "3d":
            aoa = baseline_angle(d)
        else:  # the paper's simulated sensor: atan2(dy, dx) - yaw in the world plane, blind to roll and pitch
            w, x, y, z = (float(c) for c in body_q)
            yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
            bearing = math.atan2(float(target_pos_ned[1]) - float(antenna_pos_ned[1]), float(target_pos_ned[0]) - float(antenna_pos_ned[0]))
            aoa = max(-HALF_PI, min(HALF_PI, wrap_pi(bearing - yaw - self.antenna_yaw_offset_rad)))
        off = 0.0
        if tag_yaw_rad is not None and (self.orientation_bias_rad_per_rad or self.orientation_sigma_rad_per_rad):
            a, tpos = antenna_pos_ned, target_pos_ned
            los = math.atan2(float(a[1]) - float(tpos[1]), float(a[0]) - float(tpos[0]))  # tag -> antenna, world
            off = wrap_pi(los - (tag_yaw_rad + self.tag_facing_offset_rad))
        return Geometry(rng_m, az, el, aoa, off)

    def region_sigma_gain(self, g: Geometry) -> float:
        """Noise multiplier of the working region: 1 inside +-degraded_from, growing to the gain at 90 deg."""
        a = abs(g.az_rad)
        if a <= self.degraded_from_rad or self.degraded_from_rad >= HALF_PI:
            return 1.0
        frac = min(1.0, (a - self.degraded_from_rad) / (HALF_PI - self.degraded_from_rad))
        return 1.0 + (self.degraded_sigma_gain - 1.0) * frac

    def measure(self, t: float, block: int, antenna_pos_ned, body_q, target_pos_ned, tag_yaw_rad: float | None = None) -> UwbMeasurement | None:
        """One ranging block at time ``t`` (s): a UwbMeasurement, or None for a dropout."""
        self.counts["blocks"] += 1
        u = self.rng.random()
        if u < self.dropout_rate:
            self.counts["dropouts"] += 1
            return None
        try:
            g = self.geometry(antenna_pos_ned, body_q, target_pos_ned, tag_yaw_rad)
            if not (math.isfinite(g.range_m) and math.isfinite(g.aoa_rad) and math.isfinite(g.off_facing_rad)):
                raise ValueError("non-finite geometry")
        except (ValueError, TypeError, IndexError):
            self.counts["bad_input"] += 1
            return None
        if g.range_m > self.max_range_m:
            self.counts["dropouts"] += 1
            return None
        if self.rng.random() < self.block_error_rate:
            self.counts["errors"] += 1
            return UwbMeasurement(stamp=max(0.0, float(t)), block=int(block), tag=self.tag, status="err")
        rm = max(0.0, self._range_m(g))
        if self.range_quantum_m > 0:
            rm = round(rm / self.range_quantum_m) * self.range_quantum_m
        rm = min(rm, 1000.0)
        off = g.off_facing_rad
        aoa, pdoa = self._angle(g, self.orientation_bias_rad_per_rad * off, self.orientation_sigma_rad_per_rad * abs(off))
        self.counts["ok"] += 1
        if aoa is None:
            self.counts["no_angle"] += 1
        return UwbMeasurement(
            stamp=max(0.0, float(t)),
            block=int(block),
            tag=self.tag,
            status="ok",
            range_m=round(rm, 6),
            aoa_rad=None if aoa is None else float(max(-HALF_PI, min(HALF_PI, aoa))),
            pdoa_rad=None if pdoa is None else float(max(-7.0, min(7.0, pdoa))),
            fom=0 if aoa is None else 100,
        )
