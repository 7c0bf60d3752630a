"""The leg planner and the flight plan (flightstack/guidance/flight_plan.py): pure functions, K_E in metres."""

import math

import numpy as np
import pytest

from flightstack.guidance.flight_plan import (
    MAX_CRUISE_SPEED,
    SPEED_PER_SPACING,
    flight_plan,
    leg,
    leg_spacing,
    min_cruise_speed,
    takeoff_from_floor,
)
from flightstack.mission import ItemKind, MissionItem
from flightstack.params import ParamRegistry

NAN = math.nan


def positions(items) -> np.ndarray:
    return np.array([item.position for item in items])


def test_a_leg_is_split_evenly_at_most_a_spacing_apart_and_only_its_end_is_tagged():
    items = leg(np.zeros(3), np.array([1.0, 0.0, 1.0]), 0.5, spacing=0.4, tag=7, radius=0.1)
    assert len(items) == math.ceil(math.sqrt(2) / 0.4) == 4
    np.testing.assert_allclose(positions(items), [[k / 4, 0.0, k / 4] for k in range(1, 5)])
    assert all(item.kind is ItemKind.WAYPOINT and item.yaw == 0.5 for item in items)
    assert [item.tag for item in items] == [-1, -1, -1, 7]
    assert items[-1].radius == 0.1 and all(math.isnan(item.radius) for item in items[:-1])


def test_a_leg_of_no_length_is_its_end_and_a_leg_no_room_has_raises():
    """A guard under the geofence checks: a 1e30 m leg raises instead of building 2.5e30 waypoints."""
    assert positions(leg(np.ones(3), np.ones(3), 0.0, 0.4)).tolist() == [[1.0, 1.0, 1.0]]
    with pytest.raises(ValueError, match="geofence"):
        leg(np.zeros(3), np.array([1e30, 0.0, 0.0]), 0.0, 0.4)


def test_a_leg_speed_sets_the_spacing_within_the_cruise_speeds():
    slowest = min_cruise_speed(ParamRegistry())
    assert slowest == ParamRegistry().declaration("NAV_WP_SPACING").min * SPEED_PER_SPACING
    assert leg_spacing(0.4, slowest) == 0.4  # no speed: NAV_WP_SPACING
    assert leg_spacing(0.4, slowest, -1.0) == 0.4
    assert leg_spacing(0.4, slowest, 0.43) == pytest.approx(0.5)
    assert leg_spacing(0.4, slowest, 1e-30) == pytest.approx(slowest / SPEED_PER_SPACING)
    assert leg_spacing(0.4, slowest, 5.0) == pytest.approx(MAX_CRUISE_SPEED / SPEED_PER_SPACING)


def test_a_plan_from_the_floor_takes_off_to_the_missions_take_off_height_or_the_default():
    mission = [MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.5), NAN, 0), MissionItem.waypoint(1, 0, 1.5, NAN, 1)]
    takeoff, start = takeoff_from_floor(mission, np.array([0.5, -0.5, 0.02]), 0.3, 0.01, 1.0)
    assert (takeoff.kind, takeoff.position[2], takeoff.yaw, takeoff.tag) == (ItemKind.TAKEOFF, 1.5, 0.3, 0)
    np.testing.assert_allclose(start, [0.5, -0.5, 1.51])
    takeoff, start = takeoff_from_floor(mission[1:], np.array([0.5, -0.5, 0.02]), 0.3, 0.01, 1.0)
    assert (takeoff.position[2], takeoff.tag) == (1.0, -1)
    np.testing.assert_allclose(start, [0.5, -0.5, 1.01])


def test_a_free_yaw_waypoint_turns_on_the_spot_to_face_its_leg_and_a_land_ends_the_plan():
    """Waypoint 1 (yaw free) 1 m north: a turn to face north (yaw pi/2) at the start, then the leg; waypoint 2
    (yaw 0) 0.8 m east: flown facing 0; LAND at (2, 2) flies there at the present height, then lands;
    take-offs are skipped, and nothing after the LAND is flown."""
    mission = [MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.0), NAN, 0), MissionItem.waypoint(0, 1, 1, NAN, 1),
               MissionItem.waypoint(0.8, 1, 1, 0.0, 2, radius=0.05), MissionItem(ItemKind.LAND, (2, 2, 0), NAN, 3),
               MissionItem.waypoint(0, 0, 1, 0.0, 4)]
    plan = flight_plan(mission, np.array([0.0, 0.0, 1.0]), 0.0, 0.4, 0.05)
    assert plan[0].position == (0.0, 0.0, 1.0) and plan[0].yaw == pytest.approx(math.pi / 2)
    first = plan[1:4]
    np.testing.assert_allclose(positions(first), [[0, 1 / 3, 1], [0, 2 / 3, 1], [0, 1, 1]])
    assert [item.tag for item in first] == [-1, -1, 1] and all(item.yaw == pytest.approx(math.pi / 2) for item in first)
    second = plan[4:6]
    np.testing.assert_allclose(positions(second), [[0.4, 1, 1], [0.8, 1, 1]])
    assert [item.yaw for item in second] == [0.0, 0.0] and (second[-1].tag, second[-1].radius) == (2, 0.05)
    landing = plan[6:]
    assert landing[-1].kind is ItemKind.LAND and landing[-1].position == (2.0, 2.0, 1.0) and landing[-1].tag == 3
    assert all(item.kind is ItemKind.WAYPOINT and item.yaw == 0.0 for item in landing[:-1])
    assert landing[-2].position == (2.0, 2.0, 1.0)
    assert 4 not in [item.tag for item in plan]


def test_a_leg_with_a_speed_is_spaced_by_it_and_a_yaw_is_unwrapped_toward_the_present_one():
    mission = [MissionItem.waypoint(1.0, 0, 1, -2 * math.pi + 0.1, 1, speed=0.172)]  # 0.2 m spacing
    plan = flight_plan(mission, np.array([0.0, 0.0, 1.0]), 0.0, 0.4, 0.05)
    assert len(plan) == 5 and plan[-1].position == (1.0, 0.0, 1.0)
    assert all(item.yaw == pytest.approx(0.1) for item in plan)
