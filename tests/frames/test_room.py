"""The one room: its sensor units' poses, the look-at rotation, and the modules that take the room from it."""

import numpy as np

from flightstack.geofence import Geofence, outside_room
from flightstack.params import ParamRegistry
from frames import room
from positioning.camera import default_units
from sim.sensor_units import corner_units


def test_corner_units_sit_inset_at_the_upper_corners_and_look_at_the_centre():
    poses = room.unit_poses()
    assert len(poses) == 4
    for (c, R), (sx, sy) in zip(poses, room.CORNERS):
        np.testing.assert_allclose(c, [sx * 2.9, sy * 2.9, 3.9], atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) > 0.999
        towards_centre = (np.array(room.CENTRE_M) - c) / np.linalg.norm(np.array(room.CENTRE_M) - c)
        np.testing.assert_allclose(R[2], towards_centre, atol=1e-12)
        assert R[1][2] < 0  # image rows (+y) point down: the picture is upright


def test_ceiling_unit_looks_straight_down():
    c, R = room.unit_poses(ceiling_unit=True)[4]
    np.testing.assert_allclose(c, [0.0, 0.0, 3.9], atol=1e-12)
    np.testing.assert_allclose(R[2], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_world_and_positioning_units_share_the_room_poses():
    for (c, R), unit, camera in zip(room.unit_poses(), corner_units(), default_units()):
        assert np.array_equal(unit.c, c) and np.array_equal(unit.R, R)
        assert np.array_equal(camera.c, c) and np.array_equal(camera.R, R)


def test_geofence_is_the_room_with_its_margin():
    params = ParamRegistry()
    fence = Geofence.from_params(params)
    margin = params["GF_MARGIN"]
    low, high = zip(*room.BOUNDS_M)
    np.testing.assert_allclose(fence.low, [low[0] + margin, low[1] + margin, 0.0])
    np.testing.assert_allclose(fence.high, [high[0] - margin, high[1] - margin, high[2] - margin])
    assert outside_room([high[0] - 0.01, 0.0, 1.0]) is None
    assert outside_room([high[0] + 0.01, 0.0, 1.0]) is not None
