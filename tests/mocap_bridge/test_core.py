"""The mocap bridge's pure core: re-origin, untracked bodies, vision rate limit, velocities, body names."""

from __future__ import annotations

import math

import pytest

from services.mocap_bridge.core import MocapBridgeCore, parse_body_names

NAN = float("nan")
IDENT = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
UNTRACKED = ((NAN, NAN, NAN), [NAN] * 9)


def by_topic(samples):
    out: dict[str, list] = {}
    for topic, msg in samples:
        out.setdefault(topic, []).append(msg)
    return out


def test_parse_body_names():
    xml = b"<QTM_Parameters_Ver_1.25><The_6D><Bodies>2</Bodies><Body><Name>uav </Name></Body><Body><Name>robot</Name></Body></The_6D></QTM_Parameters_Ver_1.25>\0"
    assert parse_body_names(xml) == ["uav", "robot"]


def test_first_pose_origin_zup():
    core = MocapBridgeCore(lab_frame="zup", origin="first_pose")
    assert core.set_body_names(["target", "drone"]) == []
    # lab ENU: drone at 3 m east, 4 m north, 0.15 m up; the target 1 m further north, 0.45 m up
    s = by_topic(core.on_frame(10.0, 0.0, [((3000, 5000, 450), IDENT), ((3000, 4000, 150), IDENT)]))
    v = s["truth/vehicle"][0]
    assert (v.x_m, v.y_m, v.z_m) == pytest.approx((0.0, 0.0, 0.0))
    assert v.body == "drone" and v.stamp == 10.0
    t = s["truth/target"][0]
    assert (t.x_m, t.y_m, t.z_m) == pytest.approx((1.0, 0.0, -0.3))  # north 1 m, 0.3 m above the drone's start
    # FLU identity in ENU faces east: yaw 90 deg NED
    assert v.yaw_rad == pytest.approx(math.pi / 2)
    vis = s["vehicle/vision"][0]
    assert (vis.x_m, vis.y_m, vis.z_m) == pytest.approx((0.0, 0.0, 0.0)) and vis.q == pytest.approx(v.q)
    # later frames keep that origin
    s = by_topic(core.on_frame(10.1, 0.1, [((3000, 5000, 450), IDENT), ((3500, 6000, 1150), IDENT)]))
    v = s["truth/vehicle"][0]
    assert (v.x_m, v.y_m, v.z_m) == pytest.approx((2.0, 0.5, -1.0))


def test_fixed_origin_zdown():
    core = MocapBridgeCore(lab_frame="zdown", origin="fixed", origin_lab_m=(1.0, 2.0, 0.0), target_body=None)
    core.set_body_names(["drone"])
    s = by_topic(core.on_frame(0.0, 0.0, [((1500, 2500, -1000), IDENT)]))
    v = s["truth/vehicle"][0]
    assert (v.x_m, v.y_m, v.z_m) == pytest.approx((0.5, 0.5, -1.0))
    assert v.yaw_rad == pytest.approx(0.0)
    assert "truth/target" not in s


def test_untracked_bodies_give_no_sample():
    core = MocapBridgeCore(lab_frame="zup")
    core.set_body_names(["drone", "target"])
    # before the drone is ever tracked: no origin, so no target sample either
    s = by_topic(core.on_frame(0.0, 0.0, [UNTRACKED, ((1000, 1000, 0), IDENT)]))
    assert s == {}
    assert core.counts["target_before_origin"] == 1
    s = by_topic(core.on_frame(0.1, 0.1, [((0, 0, 0), IDENT), UNTRACKED]))
    assert set(s) == {"truth/vehicle", "vehicle/vision"}
    s = by_topic(core.on_frame(0.2, 0.2, [UNTRACKED, ((1000, 2000, 0), IDENT)]))
    assert set(s) == {"truth/target"}
    assert (s["truth/target"][0].x_m, s["truth/target"][0].y_m) == pytest.approx((2.0, 1.0))
    # a partly-NaN body is untracked too, never a wrong sample
    s = by_topic(core.on_frame(0.3, 0.3, [((0, 0, 0), [NAN] + IDENT[1:]), UNTRACKED]))
    assert s == {}
    assert core.counts["drone_untracked"] == 3


def test_vision_rate_limited_truth_at_mocap_rate():
    core = MocapBridgeCore(lab_frame="zdown", vision_rate_hz=50.0, target_body=None)
    core.set_body_names(["drone"])
    counts = {"truth/vehicle": 0, "vehicle/vision": 0}
    for k in range(200):  # 2 s at 100 Hz
        for topic, _ in core.on_frame(k * 0.01, k * 0.01, [((0, 0, 0), IDENT)]):
            counts[topic] += 1
    assert counts["truth/vehicle"] == 200
    assert counts["vehicle/vision"] == pytest.approx(100, abs=2)


def test_velocity_from_mocap_time():
    core = MocapBridgeCore(lab_frame="zdown", target_body=None)
    core.set_body_names(["drone"])
    vel = []
    for k in range(30):
        t = 0.01 * k
        for topic, msg in core.on_frame(100.0 + t, t, [((1000.0 * t, -500.0 * t, 0.0), IDENT)]):
            if topic == "truth/vehicle":
                vel.append((msg.vx_m_s, msg.vy_m_s, msg.vz_m_s))
    assert vel[0] == (None, None, None)
    assert vel[-1] == pytest.approx((1.0, -0.5, 0.0), abs=1e-3)


def test_missing_body_reported():
    core = MocapBridgeCore(drone_body="uav", target_body="robot")
    assert core.set_body_names(["uav", "box"]) == ["robot"]
    assert core.set_body_names(["box"]) == ["uav", "robot"]


def test_bad_settings_refused():
    with pytest.raises(ValueError, match="lab_frame"):
        MocapBridgeCore(lab_frame="yup")
    with pytest.raises(ValueError, match="origin"):
        MocapBridgeCore(origin="wherever")
