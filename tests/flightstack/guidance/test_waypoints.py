"""Waypoint switching follows (2.92a), (2.92b) and (2.93) in constructed cases."""

import math

from flightstack.guidance.waypoints import may_advance, position_condition, yaw_condition
from flightstack.mission import ItemKind, MissionItem, Pentagon
from flightstack.navigator import Navigator, Phase

PREV = (0.0, 0.0, 3.0)
TARGET = (1.0, 0.0, 3.0)  # segment length 1 m


def test_2_92a_radius():
    """Within Delta xi_0 of the target the position condition holds, whatever lambda."""
    assert position_condition((0.95, 0.0, 3.0), TARGET, PREV, radius=0.1, lam=0.0)
    assert not position_condition((0.85, 0.0, 3.0), TARGET, PREV, radius=0.1, lam=0.0)


def test_2_92b_lambda_fraction_of_the_segment():
    """With lambda = 3/4 the condition holds once the vehicle is closer than 0.75 m to a target 1 m away."""
    assert position_condition((0.26, 0.0, 3.0), TARGET, PREV, radius=0.1, lam=0.75)
    assert not position_condition((0.24, 0.0, 3.0), TARGET, PREV, radius=0.1, lam=0.75)
    # it is a distance, not a progress along the segment: off to the side counts the same
    assert not position_condition((1.0, 0.76, 3.0), TARGET, PREV, radius=0.1, lam=0.75)
    assert position_condition((1.0, 0.74, 3.0), TARGET, PREV, radius=0.1, lam=0.75)


def test_2_93_yaw_must_also_agree():
    """Position close but yaw 10 deg off with Delta Psi_0 = 5 deg: no switch; yaw is not wrapped."""
    tol = math.radians(5)
    assert not may_advance((0.99, 0, 3), 0.0, TARGET, math.radians(10), PREV, 0.1, 0.75, tol)
    assert may_advance((0.99, 0, 3), math.radians(7), TARGET, math.radians(10), PREV, 0.1, 0.75, tol)
    assert not yaw_condition(2 * math.pi, 0.0, tol)  # a full turn is a full turn, (2.93) on continuous yaw


def test_navigator_walks_a_mission_and_counts_reached_waypoints():
    """Take-off, two waypoints, hold: the count and phases follow the conditions step by step."""
    items = [MissionItem(ItemKind.TAKEOFF, (0, 0, 1.0), 0.0), MissionItem.waypoint(1, 0, 1.08, 0.0),
             MissionItem.waypoint(2, 0, 1.08, 0.5)]
    nav = Navigator(items, home=(0.0, 0.0, 0.08), home_yaw=0.0)
    args = dict(dt=0.01, radius=0.1, lam=0.75, yaw_tol=math.radians(5), land_speed=0.3, landed_time=1.0)
    assert nav.phase is Phase.TAKEOFF and nav.target[2] == 1.08
    nav.update((0, 0, 0.5), 0.0, (0, 0, 0), **args)
    assert nav.phase is Phase.TAKEOFF
    nav.update((0, 0, 1.05), 0.0, (0, 0, 0), **args)
    assert nav.phase is Phase.WAYPOINTS and nav.active_waypoint() == 0
    nav.update((0.3, 0, 1.08), 0.0, (0, 0, 0), **args)  # 0.7 m < 0.75 * 1 m: (2.92b)
    assert nav.reached == 1 and nav.active_waypoint() == 1
    nav.update((1.95, 0, 1.08), 0.0, (0, 0, 0), **args)  # close, but yaw 0.5 rad off
    assert nav.reached == 1
    nav.update((1.5, 0, 1.08), 0.5, (0, 0, 0), **args)  # last waypoint: (2.92b) alone is not enough
    assert nav.reached == 1
    nav.update((1.95, 0, 1.08), 0.5, (0, 0, 0), **args)
    assert nav.reached == 2 and nav.phase is Phase.HOLD


def test_pentagon_fits_the_room_and_points_along_its_legs():
    """Circumradius 2 m: every waypoint 1 m inside the 6 m x 6 m walls and below the 4 m ceiling; the
    five edges are equal; each waypoint's yaw is the heading of its leg."""
    pent = Pentagon()
    items = pent.items()
    wps = [i for i in items if i.kind is ItemKind.WAYPOINT]
    # lead-in leg: turn at the take-off point, 5 lead-in waypoints, vertex 1, the turn at vertex 1
    assert len([leg for leg in pent.waypoint_legs() if leg == 0]) == 1 + 5 + 1 + 1
    for w in wps:
        assert max(abs(w.position[0]), abs(w.position[1])) <= 2.0 and w.position[2] <= 3.0
    sides = [math.dist(a, b) for a, b in pent.edges()]
    assert max(sides) - min(sides) < 1e-12 and sides[0] == pent.side()
    for a, b in zip(wps[:-1], wps[1:]):
        if math.dist(a.position[:2], b.position[:2]) > 1e-9:
            heading = math.atan2(b.position[1] - a.position[1], b.position[0] - a.position[0])
            assert abs(math.remainder(b.yaw - heading, 2 * math.pi)) < 1e-9
    assert items[-1].kind is ItemKind.LAND
