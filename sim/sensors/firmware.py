"""`firmware`: the Qorvo SDK 1.0 angle path (qorvo-uart.md), frame by frame.

Per block: the true PDoA (deg) = K sin(aoa) with K = 360 d / lambda (d = 0.01788 m between the Jolie
antennas; lambda = c / (499.2 MHz x 13) on channel 5, x 16 on channel 9), plus the device's own PDoA offset
(pdoa_offset_deg, what a calibration measures) and white per-frame noise (pdoa_sigma_deg); minus PDOAOFF
(pdoaoff_deg); wrapped into [-180 - shift, 180 - shift) with the channel's shift (+15 deg CH5, -22 deg CH9);
a moving average of the last PAVRG frames (pavrg, default 10; near +-130 deg only same-sign values);
AoA = asin(avg / K), clamped to +-90 deg. Output noise is therefore a moving average of white noise: its
autocorrelation is (PAVRG - k) / PAVRG at lag k (0.9 at 1, 0.5 at 5, 0 from 10 with PAVRG 10), and it lags
a moving tag by about half the window.

cfg: channel (5 | 9), pavrg (10), pdoaoff_deg (0), pdoa_offset_deg (= pdoaoff_deg: calibrated),
pdoa_sigma_deg (per frame; default from aoa_sigma_deg), aoa_sigma_deg (the averaged output's spread at
0 deg: 1.4 CH5, 1.6 CH9 as recorded), wrap_shift_deg (channel default), range_sigma_m (0.02), range_bias_m (0),
plus the common keys of sim.sensors.base.
"""

from __future__ import annotations

import collections
import math

from sim.sensors.base import DEG, Geometry, UwbSensorBase
from sim.targets.base import CfgReader

C_M_S = 299_792_458.0
ANTENNA_SPACING_M = 0.01788
CHANNEL_MULT = {5: 13, 9: 16}  # carrier = 499.2 MHz x this
WRAP_SHIFT_DEG = {5: 15.0, 9: -22.0}
DEFAULT_AOA_SIGMA_DEG = {5: 1.4, 9: 1.6}  # averaged output at 0 deg (uwb-characterization)
SAME_SIGN_ABOVE_DEG = 130.0


def wavelength_m(channel: int) -> float:
    return C_M_S / (499.2e6 * CHANNEL_MULT[channel])


def pdoa_full_scale_deg(channel: int) -> float:
    """K (deg): the PDoA of a tag at 90 deg, 360 d / lambda (139 deg on CH5, 172 deg on CH9)."""
    return 360.0 * ANTENNA_SPACING_M / wavelength_m(channel)


def wrap_pdoa_deg(p: float, shift_deg: float) -> float:
    """``p`` shifted, wrapped into [-180, 180) and shifted back: the result is in [-180 - shift, 180 - shift).

    This sense matches the recordings: CH5 (+15) wraps early on the positive side (+90 deg is chaotic,
    -90 deg is not), CH9 (-22) on the negative side (-60 deg is already unreliable, +45 deg is clean).
    """
    lo = -180.0 - shift_deg
    return (p - lo) % 360.0 + lo


class PdoaAverager:
    """The firmware's moving average over the last ``n`` PDoA frames (deg), same-sign near +-130 deg."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.buf: collections.deque[float] = collections.deque(maxlen=n)

    def push(self, p_deg: float) -> float:
        self.buf.append(p_deg)
        if abs(p_deg) > SAME_SIGN_ABOVE_DEG:
            same = [v for v in self.buf if (v >= 0) == (p_deg >= 0)]
            return sum(same) / len(same)
        return sum(self.buf) / len(self.buf)

    def reset(self) -> None:
        self.buf.clear()


def pdoa_to_aoa_rad(p_deg: float, k_deg: float) -> float:
    """asin(p / K), clamped to +-90 deg (the firmware's ideal linear table)."""
    return math.asin(max(-1.0, min(1.0, p_deg / k_deg)))


class FirmwareSensor(UwbSensorBase):
    model = "firmware"
    MODEL_KEYS = (
        "channel", "pavrg", "pdoaoff_deg", "pdoa_offset_deg", "wrap_shift_deg", "range_sigma_m", "range_bias_m",
        "aoa_sigma_deg", "pdoa_sigma_deg",
    )
    wrap = True  # apply the channel's wrap to each frame (the measured model takes the wrap's effects from data)

    def _read_model_cfg(self, r: CfgReader) -> None:
        self.channel = r.int("channel", 5)
        if self.channel not in CHANNEL_MULT:
            raise ValueError(f"sensor.channel: expected 5 or 9, got {self.channel}")
        self.k_deg = pdoa_full_scale_deg(self.channel)
        self.pavrg = r.int("pavrg", 10, min_value=1)
        if self.pavrg > 255:
            raise ValueError(f"sensor.pavrg: must be <= 255, got {self.pavrg}")
        self.pdoaoff_deg = r.float("pdoaoff_deg", self._default_pdoaoff())
        self.pdoa_offset_deg = r.float("pdoa_offset_deg", self.pdoaoff_deg)
        self.wrap_shift_deg = r.float("wrap_shift_deg", WRAP_SHIFT_DEG[self.channel])
        self.range_sigma_m = r.float("range_sigma_m", 0.02, min_value=0.0)
        self.range_bias_m = r.float("range_bias_m", 0.0)
        aoa_sigma_deg = r.float("aoa_sigma_deg", DEFAULT_AOA_SIGMA_DEG[self.channel], min_value=0.0)
        # the output's spread at 0 deg is sigma_frame / sqrt(pavrg) / (K in deg per rad)
        derived = aoa_sigma_deg * DEG * self.k_deg * math.sqrt(self.pavrg)
        self.pdoa_sigma_deg = r.float("pdoa_sigma_deg", derived, min_value=0.0)
        self.averager = PdoaAverager(self.pavrg)

    def _default_pdoaoff(self) -> float:
        return 0.0

    def reset(self) -> None:
        self.averager.reset()

    def _range_m(self, g: Geometry) -> float:
        return g.range_m + self.range_bias_m + self.range_sigma_m * self.rng.standard_normal()

    def frame_pdoa_deg(self, g: Geometry) -> tuple[float, float]:
        """(mean, sigma) of this frame's raw PDoA (deg) before PDOAOFF, for the block's geometry."""
        sigma = self.pdoa_sigma_deg * self.region_sigma_gain(g)
        if g.behind:
            sigma = math.hypot(sigma, self.behind_sigma_rad / DEG * self.k_deg * DEG)
        return self.k_deg * math.sin(g.aoa_rad) + self.pdoa_offset_deg, sigma

    def _angle(self, g: Geometry, extra_bias_rad: float, extra_sigma_rad: float) -> tuple[float | None, float | None]:
        if g.behind and self.rng.random() < self.behind_chaos_prob:
            raw = float(self.rng.uniform(-180.0, 180.0))
        else:
            mean, sigma = self.frame_pdoa_deg(g)
            if extra_bias_rad or extra_sigma_rad:  # the tag-orientation term, per frame, in PDoA (deg per rad: K cos aoa)
                slope = self.k_deg * max(0.2, math.cos(g.aoa_rad))
                mean += slope * extra_bias_rad
                sigma = math.hypot(sigma, slope * extra_sigma_rad)
            raw = mean + sigma * self.rng.standard_normal()
        return self._average(raw - self.pdoaoff_deg)

    def _average(self, pdoa_deg: float) -> tuple[float, float]:
        """Wrap, average, asin: the firmware's steps 2-5 for one frame's offset-corrected PDoA (deg)."""
        p = wrap_pdoa_deg(pdoa_deg, self.wrap_shift_deg) if self.wrap else pdoa_deg
        avg = self.averager.push(p)
        return pdoa_to_aoa_rad(avg, self.k_deg), avg * DEG
