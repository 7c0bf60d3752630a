"""The ground station's mission plan (K_E, ENU) and its MISSION_ITEM_INT items: frame conventions, round
trips through the local and global frames, and the thesis's pentagon."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from frames.ned import GeoOrigin
from groundstation.mission_client import MissionItemInt
from groundstation.mission_plan import PlanWaypoint, items_to_plan, pentagon_plan, plan_to_items

NAN = math.nan
ORIGIN = GeoOrigin()


def test_a_point_north_is_plus_x_and_up_is_negative_z_in_local_ned():
    """1 m north (K_E +y) is x = +1e4; 2 m east (K_E +x) is y = +2e4; 3 m up is z = -3.0."""
    (item,) = plan_to_items([PlanWaypoint([2.0, 1.0, 3.0], "waypoint")])
    assert item.frame == M.MAV_FRAME_LOCAL_NED and item.command == M.MAV_CMD_NAV_WAYPOINT
    assert (item.x, item.y, item.z) == (10_000, 20_000, -3.0)
    assert item.seq == 0 and item.current == 1 and item.autocontinue == 1
    assert item.param2 == 0.0 and math.isnan(item.param4)  # default radius, no yaw


def test_commands_radius_and_yaw_convert_to_ned():
    """Kinds map to NAV_WAYPOINT / NAV_TAKEOFF / NAV_LAND; the radius goes in param2; an ENU heading of 90 deg
    (north) is NED 0 deg, ENU 0 (east) is NED 90, ENU 180 (west) is NED -90."""
    plan = [PlanWaypoint([0, 0, 1], "takeoff", yaw_deg=90.0), PlanWaypoint([1, 0, 1], "waypoint", 0.3, 0.0),
            PlanWaypoint([1, 1, 1], "waypoint", yaw_deg=180.0), PlanWaypoint([1, 1, 0], "land")]
    items = plan_to_items(plan)
    assert [i.command for i in items] == [M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_WAYPOINT,
                                          M.MAV_CMD_NAV_LAND]
    assert [i.seq for i in items] == [0, 1, 2, 3] and [i.current for i in items] == [1, 0, 0, 0]
    assert items[1].param2 == pytest.approx(0.3)
    assert items[0].param4 == pytest.approx(0.0) and items[1].param4 == pytest.approx(90.0)
    assert items[2].param4 == pytest.approx(-90.0) and math.isnan(items[3].param4)


def test_local_round_trip_keeps_positions_to_the_item_resolution_radius_and_yaw():
    rng = np.random.default_rng(3)
    plan = [PlanWaypoint(rng.uniform(-3, 3, 3), kind, radius, yaw)
            for kind, radius, yaw in [("takeoff", NAN, NAN), ("waypoint", 0.25, 30.0), ("waypoint", NAN, -135.0),
                                      ("waypoint", 0.5, NAN), ("land", NAN, 270.0)]]
    back = items_to_plan(plan_to_items(plan), None, 0.0)
    assert [w.kind for w in back] == [w.kind for w in plan]
    for a, b in zip(plan, back):
        np.testing.assert_allclose(b.position, a.position, atol=0.5e-4)
        assert b.radius_m == pytest.approx(a.radius_m, nan_ok=True)
        if math.isnan(a.yaw_deg):
            assert math.isnan(b.yaw_deg)
        else:
            assert (b.yaw_deg - a.yaw_deg + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=1e-9)


def test_round_trip_through_the_wire_message_float32():
    """to_message / from_message keep every field; params and z come back as float32, x and y exactly."""
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    items = plan_to_items(pentagon_plan())
    back = [MissionItemInt.from_message(m) for item in items
            for m in M.MAVLink(None).parse_buffer(item.to_message(mav, 1, 1).pack(mav))]
    assert [(b.seq, b.frame, b.command, b.current, b.x, b.y) for b in back] == [
        (i.seq, i.frame, i.command, i.current, i.x, i.y) for i in items]
    for a, b in zip(items_to_plan(items, None, 0.0), items_to_plan(back, None, 0.0)):
        np.testing.assert_allclose(b.position, a.position, atol=1e-6)


def test_global_frames_decode_through_the_origin():
    """GLOBAL_INT (AMSL) and GLOBAL_RELATIVE_ALT_INT (above home) land on the K_E points they were made from;
    lat = lon = 0 takes the previous item's x, y; DO_CHANGE_SPEED and RTL are left out."""
    home_z = 0.08
    points = [np.array([1.5, -2.0, 2.5]), np.array([-0.5, 1.25, 1.0])]
    lat0, lon0, alt0 = ORIGIN.to_global(points[0])
    lat1, lon1, _ = ORIGIN.to_global(points[1])
    items = [
        MissionItemInt(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, z=1.0),
        MissionItemInt(1, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, param4=0.0,
                       x=round(lat0 * 1e7), y=round(lon0 * 1e7), z=alt0),
        MissionItemInt(2, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param2=0.5),
        MissionItemInt(3, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, param2=0.2,
                       x=round(lat1 * 1e7), y=round(lon1 * 1e7), z=points[1][2] - home_z),
        MissionItemInt(4, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_LAND),
        MissionItemInt(5, M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH),
    ]
    plan = items_to_plan(items, ORIGIN, home_z)
    assert [w.kind for w in plan] == ["takeoff", "waypoint", "waypoint", "land"]
    np.testing.assert_allclose(plan[0].position, [0.0, 0.0, 1.08], atol=1e-9)
    np.testing.assert_allclose(plan[1].position, points[0], atol=0.02)  # 1e-7 deg is 1.1 cm of latitude
    assert plan[1].yaw_deg == pytest.approx(90.0)
    np.testing.assert_allclose(plan[2].position, points[1], atol=0.02)
    assert plan[2].radius_m == pytest.approx(0.2)
    np.testing.assert_allclose(plan[3].position, [*plan[2].position[:2], home_z], atol=1e-9)


def test_global_items_need_an_origin_and_other_frames_are_refused():
    item = MissionItemInt(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, x=474725000, y=190596000, z=108.0)
    with pytest.raises(ValueError, match="GPS_GLOBAL_ORIGIN"):
        items_to_plan([item], None, 0.0)
    with pytest.raises(ValueError, match="frame"):
        items_to_plan([MissionItemInt(0, M.MAV_FRAME_BODY_FRD, M.MAV_CMD_NAV_WAYPOINT)], ORIGIN, 0.0)
    with pytest.raises(ValueError, match="kind"):
        PlanWaypoint([0, 0, 0], "loiter")


def test_the_pentagon_take_off_five_vertices_closing_at_vertex_1_and_landing_below_it():
    """Take-off at the centre to 3 m, vertices on the 2 m circle (side 2.351 m) at 3 m, vertex 1 on +x, then
    counter-clockwise (vertex 2 north of east), vertex 1 again, landing on the floor below vertex 1."""
    plan = pentagon_plan()
    assert [w.kind for w in plan] == ["takeoff"] + ["waypoint"] * 6 + ["land"]
    np.testing.assert_allclose(plan[0].position, [0.0, 0.0, 3.0])
    vertices = np.array([w.position for w in plan[1:7]])
    np.testing.assert_allclose(vertices[0], [2.0, 0.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(vertices[5], vertices[0])
    np.testing.assert_allclose(np.linalg.norm(vertices[:5, :2], axis=1), 2.0)
    np.testing.assert_allclose(vertices[:, 2], 3.0)
    sides = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
    np.testing.assert_allclose(sides, 2.351, atol=5e-4)
    angles = np.degrees(np.arctan2(vertices[:5, 1], vertices[:5, 0]))
    np.testing.assert_allclose(angles, [0.0, 72.0, 144.0, -144.0, -72.0], atol=1e-9)
    np.testing.assert_allclose(plan[7].position, [2.0, 0.0, 0.0], atol=1e-12)
    other = pentagon_plan(circumradius=1.0, height=2.0)
    np.testing.assert_allclose(other[1].position, [1.0, 0.0, 2.0], atol=1e-12)
    assert other[0].position[2] == 2.0


def test_the_pentagon_as_items():
    """Vertex 2 (72 deg) is north-east: x = 2 sin 72 deg north, y = 2 cos 72 deg east, both in 1e-4 m."""
    items = plan_to_items(pentagon_plan())
    assert (items[1].x, items[1].y, items[1].z) == (0, 20_000, -3.0)
    assert items[2].x == round(2e4 * math.sin(math.radians(72))) and items[2].y == round(2e4 * math.cos(math.radians(72)))
    assert items[0].command == M.MAV_CMD_NAV_TAKEOFF and items[0].z == -3.0
    assert items[-1].command == M.MAV_CMD_NAV_LAND and items[-1].z == 0.0
