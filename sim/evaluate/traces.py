"""Recorded traces of one run: the bus samples (or their in-process twins), as numpy arrays for the metrics.

``TraceRecorder.add(topic, msg)`` collects messages by topic (the topic names of schemas.keys); ``traces()``
turns them into ``Traces``. `uwbf evaluate` feeds it in-process, `uwbf sim` feeds it from the bus, so both
share every metric and figure. Times are the samples' stamps (s, the run's time base); positions world NED.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass, field

import numpy as np

from schemas import FollowerStatus, TruthPose, UwbMeasurement, VehicleEvent, VehicleState

_NAN = float("nan")


def _f(v: float | None) -> float:
    return _NAN if v is None else float(v)


_by_stamp = operator.attrgetter("stamp")


def _xyz(msgs) -> np.ndarray:
    """(n, 3) array of the messages' x_m, y_m, z_m (filled by column: much faster than from n tuples)."""
    a = np.empty((len(msgs), 3), float)
    a[:, 0] = [m.x_m for m in msgs]
    a[:, 1] = [m.y_m for m in msgs]
    a[:, 2] = [m.z_m for m in msgs]
    return a


@dataclass
class Traces:
    """Arrays of one run. NaN marks 'not available' (a null field). Sorted by time within each group."""

    # follower/status
    st_t: np.ndarray
    st_mode: list[str]
    st_target_xy: np.ndarray  # (n, 2) estimate, world NED, m
    st_planar_range_m: np.ndarray
    st_range_error_m: np.ndarray
    st_aoa_rad: np.ndarray
    st_theta_rad: np.ndarray
    st_meas_age_s: np.ndarray  # now - stamp of the UWB sample the estimate came from (NaN: unknown)
    # truth/vehicle and truth/target
    tv_t: np.ndarray
    tv_pos: np.ndarray  # (n, 3) NED, m
    tv_yaw: np.ndarray
    tt_t: np.ndarray
    tt_pos: np.ndarray  # (n, 3) NED, m
    # vehicle/state (the estimate the follower sees)
    vs_t: np.ndarray
    vs_pos: np.ndarray
    vs_yaw: np.ndarray
    # uwb/measurement
    uwb_t: np.ndarray
    uwb_range_m: np.ndarray
    uwb_aoa_rad: np.ndarray
    uwb_ok: np.ndarray  # bool
    # vehicle/event: (t, kind, text)
    events: list[tuple[float, str, str]] = field(default_factory=list)
    setpoints: int = 0
    st_guard: list = field(default_factory=list)  # follower/status guard state per status (None: not following)

    def shifted(self, dt_s: float) -> "Traces":
        """A copy with every time moved by ``-dt_s`` (e.g. wall-clock stamps onto the scenario's timeline)."""
        import dataclasses

        kw = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name.endswith("_t"):
                v = v - dt_s
            elif f.name == "events":
                v = [(t - dt_s, k, x) for t, k, x in v]
            kw[f.name] = v
        return Traces(**kw)

    def mode_sequence(self) -> list[str]:
        """The follower's modes in order, consecutive repeats collapsed."""
        seq: list[str] = []
        for m in self.st_mode:
            if not seq or seq[-1] != m:
                seq.append(m)
        return seq


# topic -> the TraceRecorder list its samples go to
_RECORDED_TOPICS = {
    "follower/status": "status",
    "truth/vehicle": "truth_vehicle",
    "truth/target": "truth_target",
    "vehicle/state": "state",
    "uwb/measurement": "uwb",
    "vehicle/event": "events",
}


class TraceRecorder:
    """Collects messages by topic; thread-safe enough for one writer (list appends)."""

    def __init__(self) -> None:
        self.status: list[FollowerStatus] = []
        self.truth_vehicle: list[TruthPose] = []
        self.truth_target: list[TruthPose] = []
        self.state: list[VehicleState] = []
        self.uwb: list[UwbMeasurement] = []
        self.events: list[VehicleEvent] = []
        self.setpoints = 0

    def add(self, topic: str, msg) -> None:
        """Records one sample of ``topic`` (e.g. "follower/status"); vehicle/setpoint is counted, other
        topics are ignored."""
        name = _RECORDED_TOPICS.get(topic)
        if name is not None:
            getattr(self, name).append(msg)
        elif topic == "vehicle/setpoint":
            self.setpoints += 1

    def traces(self) -> Traces:
        st = sorted(self.status, key=_by_stamp)
        tv = sorted(self.truth_vehicle, key=_by_stamp)
        tt = sorted(self.truth_target, key=_by_stamp)
        vs = sorted(self.state, key=_by_stamp)
        uw = sorted(self.uwb, key=_by_stamp)
        return Traces(
            st_t=np.array([m.stamp for m in st], float),
            st_mode=[m.mode for m in st],
            st_target_xy=np.array([(_f(m.target_x_m), _f(m.target_y_m)) for m in st], float).reshape(-1, 2),
            st_planar_range_m=np.array([_f(m.planar_range_m) for m in st], float),
            st_range_error_m=np.array([_f(m.range_error_m) for m in st], float),
            st_aoa_rad=np.array([_f(m.aoa_rad) for m in st], float),
            st_theta_rad=np.array([_f(m.theta_rad) for m in st], float),
            st_meas_age_s=np.array([_f(m.measurement_age_s) for m in st], float),
            tv_t=np.array([m.stamp for m in tv], float),
            tv_pos=_xyz(tv),
            tv_yaw=np.array([m.yaw_rad for m in tv], float),
            tt_t=np.array([m.stamp for m in tt], float),
            tt_pos=_xyz(tt),
            vs_t=np.array([m.stamp for m in vs], float),
            vs_pos=_xyz(vs),
            vs_yaw=np.array([m.yaw_rad for m in vs], float),
            uwb_t=np.array([m.stamp for m in uw], float),
            uwb_range_m=np.array([_f(m.range_m) for m in uw], float),
            uwb_aoa_rad=np.array([_f(m.aoa_rad) for m in uw], float),
            uwb_ok=np.array([m.status == "ok" for m in uw], bool),
            events=[(e.stamp, e.kind, e.text or (e.result or "")) for e in sorted(self.events, key=_by_stamp)],
            setpoints=self.setpoints,
            st_guard=[getattr(m, "guard", None) for m in st],
        )

