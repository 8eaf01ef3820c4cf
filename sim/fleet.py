"""Several vehicles in one simulation: their names, where each starts, their worlds on one clock, and how
close they came to each other. Pure (no I/O, no clock).

Vehicle k (1-based, ``uav1`` .. ``uavN``) flies the scenario displaced by ``(k - 1) * spacing_m`` east: its
drone starts there and its target moves there, all in ONE world NED frame (origin at uav1's take-off
point), so every vehicle's vehicle/state and truth compare directly, as in a mocap lab. Its random streams
are its own (``World(vehicle_index=k - 1)``): uav1 keeps exactly those of a single-vehicle run.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations
from typing import Any, Mapping

import numpy as np

MAX_VEHICLES = 10
DEFAULT_SPACING_M = 6.0  # east between neighbouring vehicles (and their targets), m


def vehicle_names(n: int) -> list[str]:
    """``uav1`` .. ``uavN``."""
    return [f"uav{k}" for k in range(1, n + 1)]


def check_fleet_size(n: int) -> None:
    """Raises ValueError unless 1 <= n <= MAX_VEHICLES."""
    if not 1 <= n <= MAX_VEHICLES:
        raise ValueError(f"setting `vehicles` (--vehicles): {n} is not a number of vehicles from 1 to {MAX_VEHICLES}")


def vehicle_offset_ned_m(index: int, spacing_m: float) -> tuple[float, float, float]:
    """World NED displacement of the vehicle with 0-based ``index`` (and of its target), m."""
    return (0.0, index * spacing_m, 0.0)


class Fleet:
    """The worlds of ``n`` vehicles of one scenario and seed, stepped together on one clock (``dt_s``)."""

    def __init__(self, scenario, n: int, seed: int | None = None, spacing_m: float = DEFAULT_SPACING_M,
                 state_period_s: float = 0.02, follower_cfg=None) -> None:
        from sim.world import World

        check_fleet_size(n)
        self.names = vehicle_names(n)
        self.worlds = [World(scenario, seed, state_period_s=state_period_s, follower_cfg=follower_cfg, vehicle_index=i,
                             offset_ned_m=vehicle_offset_ned_m(i, spacing_m)) for i in range(n)]
        self.seed = self.worlds[0].seed
        self.dt_s = self.worlds[0].dt_s

    @property
    def t(self) -> float:
        return self.worlds[0].t

    @property
    def n(self) -> int:
        """Steps taken."""
        return self.worlds[0].n

    @property
    def done(self) -> bool:
        return self.worlds[0].done

    def step(self) -> list:
        """Advances every world by one dt; their WorldOutputs, in vehicle order."""
        return [w.step() for w in self.worlds]


@dataclass(frozen=True)
class TruthTrack:
    """One vehicle's true positions: times (n,), s, and positions (n, 3), world NED, m."""

    t_s: np.ndarray
    pos_ned_m: np.ndarray


def drone_separation(tracks: Mapping[str, TruthTrack]) -> dict[str, Any]:
    """The smallest drone-to-drone distances over every pair, from truth: planar and 3-D (m), when (scenario
    time, s) and between which two. Each pair is compared on the first one's sample times within the span both
    cover, the other interpolated. None values with fewer than two vehicles or no overlap."""
    out: dict[str, Any] = {"min_drone_separation_m": None, "min_drone_separation_t_s": None, "min_drone_separation_pair": None,
                           "min_drone_separation_3d_m": None, "min_drone_separation_3d_t_s": None, "min_drone_separation_3d_pair": None}
    for a, b in combinations(sorted(tracks, key=_vehicle_order), 2):
        ta, tb = tracks[a], tracks[b]
        if len(ta.t_s) == 0 or len(tb.t_s) < 2:
            continue
        keep = (ta.t_s >= tb.t_s[0]) & (ta.t_s <= tb.t_s[-1])
        t = ta.t_s[keep]
        if len(t) == 0:
            continue
        other = np.column_stack([np.interp(t, tb.t_s, tb.pos_ned_m[:, i]) for i in range(3)])
        d = other - ta.pos_ned_m[keep]
        for suffix, dist in (("", np.hypot(d[:, 0], d[:, 1])), ("_3d", np.sqrt((d * d).sum(axis=1)))):
            i = int(np.argmin(dist))
            best = out[f"min_drone_separation{suffix}_m"]
            if best is None or dist[i] < best:
                out[f"min_drone_separation{suffix}_m"] = float(dist[i])
                out[f"min_drone_separation{suffix}_t_s"] = float(t[i])
                out[f"min_drone_separation{suffix}_pair"] = [a, b]
    return out


def _vehicle_order(name: str) -> tuple:
    digits = name.lstrip("abcdefghijklmnopqrstuvwxyz")
    return (name[: len(name) - len(digits)], int(digits) if digits.isdigit() else 0, name)


def followed(metrics: Mapping[str, Any]) -> bool:
    """True if a vehicle's run reached the follow mode and never landed on a failsafe."""
    return "follow" in (metrics.get("mode_sequence") or []) and not metrics.get("land_events")


# the fleet table's columns: (metrics key, header, format)
FLEET_COLUMNS = (
    ("range_err_rms_m", "range RMS m", ".3f"),
    ("loc_err_rms_m", "loc RMS m", ".3f"),
    ("min_separation_m", "min to target m", ".2f"),
    ("hover_events", "hovers", "d"),
    ("land_events", "lands", "d"),
)


def fleet_rows(per_vehicle: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per vehicle: its name, whether it followed, its mode sequence and the FLEET_COLUMNS metrics."""
    rows = []
    for name in sorted(per_vehicle, key=_vehicle_order):
        m = per_vehicle[name]
        row: dict[str, Any] = {"vehicle": name, "followed": followed(m), "mode_sequence": list(m.get("mode_sequence") or [])}
        row.update({key: m.get(key) for key, _h, _f in FLEET_COLUMNS})
        rows.append(row)
    return rows


def fleet_table(rows: list[dict[str, Any]], separation: Mapping[str, Any]) -> str:
    """The terminal table: one row per vehicle, then the drone-to-drone minimum (planar and 3-D, when, pair)."""
    head = ["vehicle", "followed"] + [h for _k, h, _f in FLEET_COLUMNS]
    body = [[r["vehicle"], "yes" if r["followed"] else "NO"] + [_fmt(r[k], f) for k, _h, f in FLEET_COLUMNS] for r in rows]
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in enumerate(zip(x, widths))).rstrip() for x in [head, *body]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append(separation_line(separation))
    ok = sum(r["followed"] for r in rows)
    lines.append(f"followed: {ok}/{len(rows)} vehicles" + ("" if ok == len(rows) else f", {len(rows) - ok} did NOT follow"))
    return "\n".join(lines)


def separation_line(sep: Mapping[str, Any]) -> str:
    if sep.get("min_drone_separation_m") is None:
        return "drone-to-drone: n/a (fewer than two vehicles with truth)"
    pa, pb = sep["min_drone_separation_pair"]
    qa, qb = sep["min_drone_separation_3d_pair"]
    return (f"drone-to-drone minimum: planar {sep['min_drone_separation_m']:.2f} m ({pa}-{pb} at t {sep['min_drone_separation_t_s']:.2f} s), "
            f"3-D {sep['min_drone_separation_3d_m']:.2f} m ({qa}-{qb} at t {sep['min_drone_separation_3d_t_s']:.2f} s)")


def fleet_report_md(title: str, rows: list[dict[str, Any]], separation: Mapping[str, Any], source: str) -> str:
    """report.md of a fleet run folder: the per-vehicle table (linking each vehicle's own report) and the
    drone-to-drone minimum."""
    head = ["vehicle", "followed", "modes"] + [h for _k, h, _f in FLEET_COLUMNS]
    lines = [f"# {title}: fleet of {len(rows)}", "", f"Source: {source}.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [f"[{r['vehicle']}]({r['vehicle']}/report.md)", "yes" if r["followed"] else "**no**", " -> ".join(r["mode_sequence"]) or "-"]
        cells += [_fmt(r[k], f) for k, _h, f in FLEET_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", separation_line(separation) + " (from truth/vehicle, world NED).", ""]
    return "\n".join(lines)


def _fmt(v: Any, fmt: str) -> str:
    if v is None:
        return "n/a"
    if fmt == "d":
        return str(int(v))
    return format(float(v), fmt)
