"""Frame conversions of the mocap bridge, checked against hand-computed poses and against the fake QTM
server through the real qtm-rt client (position and quaternion, both lab frames, several headings, and the
column-major rotation order)."""

from __future__ import annotations

import asyncio
import math
import struct

import numpy as np
import pytest

from services.mocap_bridge.frames import lab_pose_to_ned, matrix_to_quat, rotation_from_qtm, yaw_of
from sim.devices.qtm_server import FakeQtmServer

HEADINGS_DEG = [0.0, 30.0, 90.0, 135.0, 180.0, -45.0, -90.0, -150.0]


def yaw_quat(yaw_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))


def same_quat(a, b, tol=1e-6) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return bool(np.allclose(a, b, atol=tol) or np.allclose(a, -b, atol=tol))


def enu_yaw_column_major(yaw_enu_rad: float) -> list[float]:
    """A body FLU yawed by yaw_enu (counter-clockwise from east) as QTM sends it: column by column."""
    c, s = math.cos(yaw_enu_rad), math.sin(yaw_enu_rad)
    # R = [[c, -s, 0], [s, c, 0], [0, 0, 1]]; columns: (c, s, 0), (-s, c, 0), (0, 0, 1)
    return [c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0]


def test_column_major_rotation_order():
    """Element k of QTM's 9 floats is row k % 3, column k // 3: reading them row-major flips the yaw."""
    m = enu_yaw_column_major(math.radians(60))
    r = rotation_from_qtm(m)
    assert r[1, 0] == pytest.approx(math.sin(math.radians(60)))  # body x points north-east-ish: +y component
    assert r[0, 1] == pytest.approx(-math.sin(math.radians(60)))
    _, r_ned = lab_pose_to_ned((0, 0, 0), m, "zup")
    assert math.degrees(yaw_of(r_ned)) == pytest.approx(30.0)  # 60 deg from east = 30 deg from north
    # the same 9 floats read row-major are the transpose: the ENU yaw flips sign (-60), i.e. 150 deg NED
    wrong = list(np.asarray(m).reshape(3, 3).T.reshape(9))
    _, r_wrong = lab_pose_to_ned((0, 0, 0), wrong, "zup")
    assert math.degrees(yaw_of(r_wrong)) == pytest.approx(150.0)


@pytest.mark.parametrize("yaw_ned_deg", HEADINGS_DEG)
def test_zup_heading_and_quaternion(yaw_ned_deg):
    yaw_ned = math.radians(yaw_ned_deg)
    yaw_enu = math.pi / 2 - yaw_ned  # the reference's check: yaw_ned = pi/2 - yaw_enu
    p, r = lab_pose_to_ned((2000.0, 1000.0, 500.0), enu_yaw_column_major(yaw_enu), "zup")
    assert p == pytest.approx([1.0, 2.0, -0.5])  # east 2 m, north 1 m, up 0.5 m
    err = (math.degrees(yaw_of(r)) - yaw_ned_deg + 180.0) % 360.0 - 180.0
    assert err == pytest.approx(0.0, abs=1e-9)
    assert same_quat(matrix_to_quat(r), yaw_quat(yaw_ned))


@pytest.mark.parametrize("yaw_ned_deg", HEADINGS_DEG)
def test_zdown_heading_is_unchanged(yaw_ned_deg):
    yaw = math.radians(yaw_ned_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    m = [c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0]  # FRD yawed clockwise seen from above (z down), column-major
    p, r = lab_pose_to_ned((1000.0, -2000.0, -400.0), m, "zdown")
    assert p == pytest.approx([1.0, -2.0, -0.4])
    assert same_quat(matrix_to_quat(r), yaw_quat(yaw))


def test_zup_pitch_and_roll():
    # facing north, nose 10 deg up: body x (FLU) in ENU = (0, cos10, sin10)
    a = math.radians(10)
    x_b = (0.0, math.cos(a), math.sin(a))
    y_b = (-1.0, 0.0, 0.0)  # left = west
    z_b = (0.0, -math.sin(a), math.cos(a))
    _, r = lab_pose_to_ned((0, 0, 0), [*x_b, *y_b, *z_b], "zup")
    pitch = math.asin(-r[2, 0])
    roll = math.atan2(r[2, 1], r[2, 2])
    assert math.degrees(pitch) == pytest.approx(10.0)  # FRD: nose up is positive pitch
    assert roll == pytest.approx(0.0, abs=1e-12)
    # facing north, rolled right wing down by 20 deg: FLU's left axis y points up-west
    b = math.radians(20)
    x_b = (0.0, 1.0, 0.0)
    y_b = (-math.cos(b), 0.0, math.sin(b))
    z_b = (math.sin(b), 0.0, math.cos(b))
    _, r = lab_pose_to_ned((0, 0, 0), [*x_b, *y_b, *z_b], "zup")
    assert math.degrees(math.atan2(r[2, 1], r[2, 2])) == pytest.approx(20.0)  # FRD roll right positive
    assert math.degrees(yaw_of(r)) == pytest.approx(0.0, abs=1e-9)


def test_untracked_body_is_none():
    nan = float("nan")
    assert lab_pose_to_ned((nan, nan, nan), [nan] * 9, "zup") is None
    assert lab_pose_to_ned((1.0, 2.0, 3.0), [nan] * 9, "zdown") is None


def test_fake_server_sends_column_major_mm():
    """The fake server's own bytes, decoded by hand (no qtm-rt): a 60 deg ENU yaw, 2 m east, 1 m north."""
    srv = FakeQtmServer(bodies=["drone"], lab_frame="zup")
    srv.update("drone", (1.0, 2.0, -0.5), yaw_quat(math.radians(30)))
    pkt = srv.data_packet()
    size, kind = struct.unpack_from("<II", pkt, 0)
    assert (size, kind) == (len(pkt), 3)
    _, frame, ncomp = struct.unpack_from("<qII", pkt, 8)
    assert ncomp == 1
    csize, ctype = struct.unpack_from("<II", pkt, 24)
    assert ctype == 5 and csize == len(pkt) - 24
    nbodies, _, _ = struct.unpack_from("<Ihh", pkt, 32)
    assert nbodies == 1
    vals = struct.unpack_from("<12f", pkt, 40)
    assert vals[:3] == pytest.approx((2000.0, 1000.0, 500.0))
    assert vals[3:] == pytest.approx(enu_yaw_column_major(math.radians(60)), abs=1e-6)


async def _stream(port: int, n: int = 3):
    import qtm_rt

    conn = await qtm_rt.connect("127.0.0.1", port=port, version="1.25", timeout=3)
    assert conn is not None
    xml = await conn.get_parameters(parameters=["6d"])
    got: list = []
    done = asyncio.Event()

    def on_packet(packet):
        got.append(packet.get_6d()[1])
        if len(got) >= n:
            done.set()

    await conn.stream_frames(frames="frequency:100", components=["6d"], on_packet=on_packet)
    await asyncio.wait_for(done.wait(), 5)
    await conn.stream_frames_stop()
    conn.disconnect()
    return xml, got[-1]


@pytest.mark.parametrize("lab_frame", ["zup", "zdown"])
def test_roundtrip_through_real_qtm_client(lab_frame):
    """World pose -> fake QTM (lab frame) -> qtm-rt client -> bridge conversion == the world pose."""
    from services.mocap_bridge.core import parse_body_names

    with FakeQtmServer(bodies=["drone", "target"], lab_frame=lab_frame) as srv:
        for yaw_deg in (0.0, 60.0, 120.0, -100.0):
            roll, pitch, yaw = math.radians(5), math.radians(-8), math.radians(yaw_deg)
            cr, sr, cp, sp, cy, sy = (math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2),
                                      math.cos(yaw / 2), math.sin(yaw / 2))
            q = (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
            srv.update("drone", (1.5, -0.7, -1.2), q)
            srv.untrack("target")
            xml, bodies = asyncio.run(_stream(srv.port))
            assert parse_body_names(xml) == ["drone", "target"]
            (pos, rot), (tpos, trot) = bodies
            p, r = lab_pose_to_ned((pos.x, pos.y, pos.z), rot.matrix, lab_frame)
            assert p == pytest.approx([1.5, -0.7, -1.2], abs=1e-4)
            assert same_quat(matrix_to_quat(r), q, tol=1e-5)
            assert math.degrees(yaw_of(r)) == pytest.approx(yaw_deg, abs=1e-3)
            assert lab_pose_to_ned((tpos.x, tpos.y, tpos.z), trot.matrix, lab_frame) is None  # untracked: NaN


def test_body_convention_setting():
    """A z-up lab whose body was defined FRD (x forward, y right, z down): level, facing north."""
    m = [0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0]  # columns: x north, y east, z down (in ENU)
    _, r = lab_pose_to_ned((0, 0, 0), m, "zup", "frd")
    assert np.allclose(r, np.eye(3))
    # the same matrix read as an FLU body is upside down (roll 180 deg): the setting matters
    _, r_flu = lab_pose_to_ned((0, 0, 0), m, "zup", "flu")
    assert math.degrees(abs(math.atan2(r_flu[2, 1], r_flu[2, 2]))) == pytest.approx(180.0)
    with pytest.raises(ValueError, match="body_convention"):
        lab_pose_to_ned((0, 0, 0), m, "zup", "nwu")


def test_fake_server_current_frame_and_errors():
    import qtm_rt

    async def go(port):
        conn = await qtm_rt.connect("127.0.0.1", port=port, version="1.25", timeout=3)
        pkt = await conn.get_current_frame(components=["6d"])
        with pytest.raises(qtm_rt.QRTCommandException):
            await conn.get_parameters(parameters=["3d"])
        conn.disconnect()
        return pkt

    with FakeQtmServer(bodies=["drone"], lab_frame="zdown") as srv:
        srv.update("drone", (0.25, 0.5, -1.0), yaw_quat(0.0))
        pkt = asyncio.run(go(srv.port))
        (pos, _rot), = pkt.get_6d()[1]
        assert (pos.x, pos.y, pos.z) == pytest.approx((250.0, 500.0, -1000.0))
        assert srv.commands[-1] == "getparameters 3d"
