"""`gaussian`: white noise of set sigmas on range and angle (the paper's simulation, Sec. VII.A).

cfg: range_sigma_m (0.02), aoa_sigma_deg (2.0), range_bias_m (0.0), aoa_bias_deg (0.0), range_noise_on
("slant": the radio's error, default; "planar": the paper's simulated sensor, which put its noise on the
planar range: the slant range is rebuilt from the noisy planar range and the true height difference, so
that a follower projecting it with eq. 3 sees exactly range_sigma_m), plus the common keys of
sim.sensors.base. No memory: successive angle errors are independent.
"""

from __future__ import annotations

import math

from sim.sensors.base import DEG, HALF_PI, Geometry, UwbSensorBase
from sim.targets.base import CfgReader


class GaussianSensor(UwbSensorBase):
    model = "gaussian"
    MODEL_KEYS = ("range_sigma_m", "aoa_sigma_deg", "range_bias_m", "aoa_bias_deg", "range_noise_on")

    def _read_model_cfg(self, r: CfgReader) -> None:
        self.range_sigma_m = r.float("range_sigma_m", 0.02, min_value=0.0)
        self.aoa_sigma_rad = r.float("aoa_sigma_deg", 2.0, min_value=0.0) * DEG
        self.range_bias_m = r.float("range_bias_m", 0.0)
        self.aoa_bias_rad = r.float("aoa_bias_deg", 0.0) * DEG
        self.range_noise_on = r.str("range_noise_on", "slant", choices=("slant", "planar"))

    def _range_m(self, g: Geometry) -> float:
        noise = self.range_bias_m + self.range_sigma_m * self.rng.standard_normal()
        if self.range_noise_on == "planar":
            planar = g.range_m * math.cos(g.el_rad)
            dh = g.range_m * math.sin(g.el_rad)
            return math.hypot(max(0.0, planar + noise), dh)
        return g.range_m + noise

    def _angle(self, g: Geometry, extra_bias_rad: float, extra_sigma_rad: float) -> tuple[float | None, float | None]:
        if g.behind:
            if self.rng.random() < self.behind_chaos_prob:
                return float(self.rng.uniform(-HALF_PI, HALF_PI)), None
            sigma = math.hypot(self.behind_sigma_rad, extra_sigma_rad)
        else:
            sigma = math.hypot(self.aoa_sigma_rad * self.region_sigma_gain(g), extra_sigma_rad)
        aoa = g.aoa_rad + self.aoa_bias_rad + extra_bias_rad + sigma * self.rng.standard_normal()
        return max(-HALF_PI, min(HALF_PI, aoa)), None
