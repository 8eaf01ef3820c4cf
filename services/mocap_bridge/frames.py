"""Pure frame conversions of the mocap bridge: QTM lab frame -> world NED, body -> FRD. No I/O.

QTM sends a body's position (mm, lab frame) and its rotation matrix R (body -> lab, v_lab = R v_body) as
9 floats in COLUMN-major order (r11, r21, r31, r12, ...): row i is elements i, i+3, i+6. Reading them
row-major transposes R and flips the yaw's sign.

Lab frames: "zup" (x east, y north, z up: ENU, the usual Qualisys set-up) or "zdown" (x north, y east,
z down: already NED, the paper's lab). Body conventions: "flu" (x forward, y left, z up) or "frd";
"auto" takes flu for zup and frd for zdown. Result: position NED (m) and the attitude FRD -> NED.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

LAB_FRAMES = ("zup", "zdown")
BODY_CONVENTIONS = ("auto", "flu", "frd")

# world NED <- lab
_NED_FROM_LAB = {
    "zup": np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
    "zdown": np.eye(3),
}
# body (as tracked) <- FRD
_BODY_FROM_FRD = {"flu": np.diag([1.0, -1.0, -1.0]), "frd": np.eye(3)}


def resolve_body_convention(lab_frame: str, body_convention: str) -> str:
    if lab_frame not in LAB_FRAMES:
        raise ValueError(f"lab_frame must be one of {LAB_FRAMES}, not {lab_frame!r}")
    if body_convention not in BODY_CONVENTIONS:
        raise ValueError(f"body_convention must be one of {BODY_CONVENTIONS}, not {body_convention!r}")
    if body_convention == "auto":
        return "flu" if lab_frame == "zup" else "frd"
    return body_convention


def rotation_from_qtm(matrix9: Sequence[float]) -> np.ndarray:
    """The 3x3 rotation (body -> lab) from QTM's 9 column-major floats."""
    m = np.asarray(matrix9, dtype=float)
    if m.shape != (9,):
        raise ValueError("a QTM rotation has 9 elements")
    return m.reshape(3, 3).T  # element k is row k % 3, column k // 3


def matrix_to_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (re-orthonormalised first)."""
    u, _, vt = np.linalg.svd(np.asarray(r, dtype=float))
    r = u @ vt
    if np.linalg.det(r) < 0:
        raise ValueError("not a rotation (det < 0)")
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        w, x, y, z = (r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        w, x, y, z = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        w, x, y, z = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s
    q = np.array([w, x, y, z])
    q /= np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


def yaw_of(r_ned_frd: np.ndarray) -> float:
    """Heading (rad, 0 north, + clockwise, (-pi, pi]) of an FRD -> NED rotation."""
    return math.atan2(r_ned_frd[1, 0], r_ned_frd[0, 0])


def lab_position_to_ned(position_lab_m: Sequence[float], lab_frame: str) -> np.ndarray:
    return _NED_FROM_LAB[lab_frame] @ np.asarray(position_lab_m, dtype=float)


def lab_pose_to_ned(position_mm: Sequence[float], matrix9: Sequence[float], lab_frame: str, body_convention: str = "auto") -> tuple[np.ndarray, np.ndarray] | None:
    """(position NED m (3,), rotation FRD -> NED (3x3)) of one QTM body; None if untracked (any NaN)."""
    p = np.asarray(position_mm, dtype=float)
    m = np.asarray(matrix9, dtype=float)
    if p.shape != (3,) or m.shape != (9,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(m))):
        return None
    conv = resolve_body_convention(lab_frame, body_convention)
    a = _NED_FROM_LAB[lab_frame]
    r_lab_body = rotation_from_qtm(m)
    r_ned_frd = a @ r_lab_body @ _BODY_FROM_FRD[conv]
    return a @ (p / 1000.0), r_ned_frd
