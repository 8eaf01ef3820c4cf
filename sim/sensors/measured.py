"""`measured`: the firmware path with the range bias and angle mapping fitted to the real kit's recordings.

Parameters come from sim/sensors/measured_ch{5,9}.json (written by ``python -m sim.sensors.fit_measured``
from shared/datasets/uwb-characterization). For a block at slant range r and baseline angle a (deg, the
array's reading of the 3-D geometry), the four surrounding (range, angle) cells are blended bilinearly
(ranges outside the recorded ones are clamped): reliable cells give the per-frame PDoA mean P and noise s,
which go through the firmware's PDOAOFF, wrap, PAVRG average and asin (sim.sensors.firmware); chaotic cells
(the recordings' clamping and sign flips) are chosen with their bilinear weight and give the recording's
quantiles through a Gaussian AR(1) copula with the recording's lag-1 autocorrelation. Behind the antenna,
the DIETRO recordings (channel 9) are used the same way. Range: r + bias(r, a) + N(0, sigma(r, a)).

cfg: channel (5 | 9), pavrg (10, as recorded; another value changes the averaging, not the per-frame
noise), pdoaoff_deg (the recordings' calibration: CH5 7, CH9 10; another value shifts the PDoA),
distance_offset (true: CH5's distance-dependent PDoA offset), params_file (another fitted JSON), plus
the tag-orientation term and the other common keys of sim.sensors.base.
"""

from __future__ import annotations

import bisect
import json
import math
from functools import lru_cache
from pathlib import Path

import numpy as np

from sim.sensors.base import DEG, HALF_PI, Geometry
from sim.sensors.firmware import FirmwareSensor, PdoaAverager
from sim.targets.base import CfgReader

HERE = Path(__file__).resolve().parent


def params_path(channel: int) -> Path:
    return HERE / f"measured_ch{channel}.json"


@lru_cache(maxsize=8)
def load_params(path: str) -> dict:
    p = Path(path)
    if not p.exists():
        raise ValueError(f"sensor.params_file: {p} does not exist (run python -m sim.sensors.fit_measured)")
    return json.loads(p.read_text())


def _norm_cdf(z: float) -> float:
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


class _Table:
    """The fitted tables as numpy arrays, with bilinear lookups."""

    def __init__(self, params: dict) -> None:
        self.ranges = np.array(params["ranges_m"], dtype=float)
        self.angles = np.array(params["angles_deg"], dtype=float)
        self.range_list = [float(v) for v in self.ranges]
        self.angle_list = [float(v) for v in self.angles]
        self.reliable = np.array(params["reliable"], dtype=bool)
        nan = float("nan")
        self.pdoa = np.array([[nan if v is None else v for v in row] for row in params["pdoa_mean_deg"]])
        self.sigma = np.array([[nan if v is None else v for v in row] for row in params["pdoa_sigma_deg"]])
        self.rbias = np.array(params["range_bias_m"], dtype=float)
        self.rsig = np.array(params["range_sigma_m"], dtype=float)
        # plain nested lists for the per-block lookups (numpy scalar indexing is slow)
        self.rel_l = self.reliable.tolist()
        self.pdoa_l, self.sigma_l = self.pdoa.tolist(), self.sigma.tolist()
        self.rbias_l, self.rsig_l = self.rbias.tolist(), self.rsig.tolist()
        self.chaos = params["chaos"]
        self.q_levels = np.linspace(0.0, 1.0, len(next(c for row in self.chaos for c in row if c)["quantiles_deg"])) if any(
            c for row in self.chaos for c in row) else np.linspace(0, 1, 41)
        off = params.get("offset_residual") or []
        self.off_r = np.array([o["range_m"] for o in off], dtype=float)
        self.off_v = np.array([o["residual_pdoa_deg"] for o in off], dtype=float)
        self.off_r_list = [float(v) for v in self.off_r]
        self.off_v_list = [float(v) for v in self.off_v]
        self.behind = params.get("behind") or []
        self.behind_angles = np.array([b["angle_deg"] for b in self.behind], dtype=float)

    @staticmethod
    def _bracket(grid: list[float], x: float) -> tuple[int, int, float]:
        if x <= grid[0] or len(grid) == 1:
            return 0, 0, 0.0
        if x >= grid[-1]:
            n = len(grid) - 1
            return n, n, 0.0
        j = bisect.bisect_right(grid, x) - 1
        return j, j + 1, (x - grid[j]) / (grid[j + 1] - grid[j])

    def cells(self, range_m: float, angle_deg: float) -> list[tuple[int, int, float]]:
        i0, i1, fr = self._bracket(self.range_list, range_m)
        j0, j1, fa = self._bracket(self.angle_list, angle_deg)
        out = {}
        for i, wi in ((i0, 1 - fr), (i1, fr)):
            for j, wj in ((j0, 1 - fa), (j1, fa)):
                w = wi * wj
                if w > 0:
                    out[(i, j)] = out.get((i, j), 0.0) + w
        return [(i, j, w) for (i, j), w in out.items()]

    def offset_residual(self, range_m: float) -> float:
        """CH5's PDoA offset at ``range_m`` minus its linear blend between the fitted ranges (deg)."""
        r, v = self.off_r_list, self.off_v_list
        if not r:
            return 0.0
        i0, i1, f = self._bracket(r, range_m)
        return v[i0] + f * (v[i1] - v[i0])


class MeasuredSensor(FirmwareSensor):
    model = "measured"
    MODEL_KEYS = ("channel", "params_file", "distance_offset", "pavrg", "pdoaoff_deg")
    # the wrap's effects (clamping, sign flips) are in the chaotic cells; with the kit's real PDoA-to-angle
    # table unknown, an ideal-table wrap would put them at the wrong angles (e.g. CH9 -45 deg is clean)
    wrap = False

    def _read_model_cfg(self, r: CfgReader) -> None:
        channel = r.int("channel", 5)
        if channel not in (5, 9):
            raise ValueError(f"sensor.channel: expected 5 or 9, got {channel}")
        path = r.str("params_file", None) or str(params_path(channel))
        self.params = load_params(path)
        self.table = _Table(self.params)
        self.distance_offset = r.bool("distance_offset", True)
        # the firmware path with the recorded settings; noise comes from the table, not from sigmas
        self.channel = channel
        self.k_deg = float(self.params["k_deg"])
        self.wrap_shift_deg = float(self.params["wrap_shift_deg"])
        self.pavrg = r.int("pavrg", int(self.params["pavrg"]), min_value=1)
        self.pdoaoff_cal_deg = float(self.params["pdoaoff_cal_deg"])
        self.pdoaoff_deg = r.float("pdoaoff_deg", self.pdoaoff_cal_deg)
        self.averager = PdoaAverager(self.pavrg)
        self._z = 0.0  # the chaotic cells' AR(1) latent state
        self._cells_of: Geometry | None = None
        self._cells_val: list[tuple[int, int, float]] = []

    def reset(self) -> None:
        super().reset()
        self._z = 0.0

    def _angle_deg(self, g: Geometry) -> float:
        return g.aoa_rad / DEG

    def _cells(self, g: Geometry) -> list[tuple[int, int, float]]:
        """The blended cells of this block's geometry (computed once per block)."""
        if self._cells_of is not g:
            self._cells_of = g
            self._cells_val = self.table.cells(g.range_m, self._angle_deg(g))
        return self._cells_val

    def _range_m(self, g: Geometry) -> float:
        t = self.table
        if g.behind and self.table.behind:
            b = self._behind_cell(g)
            bias, sig = b["range_bias_m"], b["range_sigma_m"]
        else:
            bias = sig = 0.0
            for i, j, w in self._cells(g):
                bias += w * t.rbias_l[i][j]
                sig += w * t.rsig_l[i][j]
        return g.range_m + bias + sig * self.rng.standard_normal()

    def _behind_cell(self, g: Geometry) -> dict:
        # angle from the antenna's back direction, signed like the front angle it mirrors
        back = math.copysign(math.pi - abs(g.az_rad), g.az_rad) / DEG
        k = int(np.argmin(np.abs(self.table.behind_angles - back)))
        return self.table.behind[k]

    def _draw_chaotic(self, entry: dict) -> float:
        rho = float(entry.get("rho", entry["ac1"]))
        self._z = rho * self._z + math.sqrt(1.0 - rho * rho) * self.rng.standard_normal()
        u = _norm_cdf(self._z)
        return float(np.interp(u, self.table.q_levels, entry["quantiles_deg"])) * DEG

    def _angle(self, g: Geometry, extra_bias_rad: float, extra_sigma_rad: float) -> tuple[float | None, float | None]:
        t = self.table
        if g.behind and t.behind:
            aoa = self._draw_chaotic(self._behind_cell(g)) + extra_bias_rad + extra_sigma_rad * self.rng.standard_normal()
            return max(-HALF_PI, min(HALF_PI, aoa)), None
        cells = self._cells(g)
        w_rel = sum(w for i, j, w in cells if t.rel_l[i][j])
        if w_rel < 1.0 and self.rng.random() >= w_rel:
            chaotic = [(w, t.chaos[i][j]) for i, j, w in cells if not t.rel_l[i][j]]
            weights = np.array([w for w, _ in chaotic])
            entry = chaotic[int(self.rng.choice(len(chaotic), p=weights / weights.sum()))][1]
            aoa = self._draw_chaotic(entry) + extra_bias_rad + extra_sigma_rad * self.rng.standard_normal()
            return max(-HALF_PI, min(HALF_PI, aoa)), None
        p = sum(w * t.pdoa_l[i][j] for i, j, w in cells if t.rel_l[i][j]) / w_rel
        s = sum(w * t.sigma_l[i][j] for i, j, w in cells if t.rel_l[i][j]) / w_rel
        if self.distance_offset:
            p += t.offset_residual(g.range_m)
        if extra_bias_rad or extra_sigma_rad:
            slope = self.k_deg * max(0.2, math.cos(g.aoa_rad))
            p += slope * extra_bias_rad
            s = math.hypot(s, slope * extra_sigma_rad)
        raw = p + self.pdoaoff_cal_deg + s * self.rng.standard_normal()  # before PDOAOFF, as the radio measures
        return self._average(raw - self.pdoaoff_deg)
