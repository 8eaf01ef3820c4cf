"""Reading characterization recordings in the layout of shared/datasets/uwb-characterization.

::

    misure_CH5/Aoas/RANGE_150/AOA__r=150__a=+15.csv        measured AoA, deg, one per line
    misure_CH5/Ranges/RANGE_150/RANGE__r=150__a=+15.csv    measured range, cm (same placement)
    misure_CH9/{Aoas,Ranges}/MISURE_ALTEZZE/...__h=046.csv  200 cm planar, tag height h (negative-side angles)
    misure_CH9/{Aoas,Ranges}/DIETRO_100/dietro_...          tag BEHIND the antenna at 100 cm
    PDOAOFF/pdoa_taratura__dist=150_pdoaoff=7.csv           raw PDoA, deg, tag at 0 deg

Angles: 0 straight ahead, positive clockwise seen from above. Values stay in the files' units (deg, cm).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Placement:
    """One static placement: the true position and the measured series (deg, cm; NaN-free)."""

    channel: int
    kind: str  # "grid" (in front), "height", "behind"
    range_cm: float  # true range (planar for "height")
    angle_deg: float  # true angle (for "behind": the angle as seen from the front, see the paper)
    height_cm: float | None
    aoa_deg: np.ndarray
    meas_range_cm: np.ndarray


@dataclass(frozen=True)
class OffsetRecording:
    distance_cm: float
    chosen_offset_deg: float
    pdoa_deg: np.ndarray


_GRID = re.compile(r"^AOA__r=(\d+)__a=([+-]?\d+)\.csv$")
_BEHIND = re.compile(r"^dietro_AOA__r=(\d+)__a=([+-]?\d+)\.csv$")
_HEIGHT = re.compile(r"^AOA__r=(\d+)__a=([+-]?\d+)__h=(\d+)\.csv$")
_OFFSET = re.compile(r"^pdoa_taratura__dist=(\d+)_pdoaoff=(-?\d+)\.csv$")


def _read(path: Path) -> np.ndarray:
    a = np.genfromtxt(path, delimiter=",", dtype=float)
    a = np.atleast_1d(a).ravel()
    return a[np.isfinite(a)]


def _pair(a: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = min(len(a), len(r))
    return a[:n], r[:n]


def channels(root: str | Path) -> list[int]:
    out = []
    for p in sorted(Path(root).glob("misure_CH*")):
        m = re.match(r"misure_CH(\d+)$", p.name)
        if m and p.is_dir():
            out.append(int(m.group(1)))
    return out


# placements by range and angle: (kind, AoA files below Aoas/, their names, the AoA file's prefix -> the range file's)
_RANGE_ANGLE_SETS = (
    ("grid", "RANGE_*/AOA__*.csv", _GRID, "AOA__", "RANGE__"),
    ("behind", "DIETRO_*/dietro_AOA__*.csv", _BEHIND, "dietro_AOA__", "dietro_RANGE__"),
)


def load_channel(root: str | Path, channel: int) -> list[Placement]:
    """Every placement of one channel (grid, heights, behind); pairs AoA and range files by placement."""
    base = Path(root) / f"misure_CH{channel}"
    if not base.is_dir():
        raise FileNotFoundError(f"{base} does not exist")
    out: list[Placement] = []
    for kind, pattern, name_re, aoa_prefix, range_prefix in _RANGE_ANGLE_SETS:
        for f in sorted((base / "Aoas").glob(pattern)):
            m = name_re.match(f.name)
            if not m:
                continue
            rf = base / "Ranges" / f.parent.name / f.name.replace(aoa_prefix, range_prefix, 1)
            if not rf.exists():
                continue
            a, r = _pair(_read(f), _read(rf))
            out.append(Placement(channel, kind, float(m.group(1)), float(m.group(2)), None, a, r))
    for f in sorted((base / "Aoas").glob("MISURE_ALTEZZE/H_*/AOA__*.csv")):
        m = _HEIGHT.match(f.name)
        if not m:
            continue
        r_cm, a_deg, h_cm = int(m.group(1)), int(m.group(2)), int(m.group(3))
        # the range files drop the zero padding and the angle's padding: RANGE__r=200__a=30__h=46.csv
        rf = base / "Ranges" / "MISURE_ALTEZZE" / f"RANGE__r={r_cm}__a={a_deg}__h={h_cm}.csv"
        r = _read(rf) if rf.exists() else np.zeros(0)
        a = _read(f)
        if len(r):
            a, r = _pair(a, r)
        # the heights were measured on the negative side (paper, Fig. 16: 0, -30, -60, -75 deg)
        out.append(Placement(channel, "height", float(r_cm), -float(abs(a_deg)), float(h_cm), a, r))
    return out


def load_offsets(root: str | Path) -> list[OffsetRecording]:
    out = []
    for f in sorted((Path(root) / "PDOAOFF").glob("pdoa_taratura__*.csv")):
        m = _OFFSET.match(f.name)
        if m:
            out.append(OffsetRecording(float(m.group(1)), float(m.group(2)), _read(f)))
    return sorted(out, key=lambda o: o.distance_cm)
