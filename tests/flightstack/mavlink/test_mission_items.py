"""MAVLink mission items to K_E (flightstack/mavlink/mission_items.py): each item's point in the three frame
families, and the MAV_MISSION_INVALID_PARAM* of numbers an item's command cannot take. The items' flight
(acceptance against the geofence, the plan) is tested through the vehicle in test_mission_protocol.py."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.mission_items import item_position, parameter_error
from flightstack.mavlink.mission_protocol import StoredItem
from frames.ned import GeoOrigin

NAN = math.nan
ORIGIN = GeoOrigin()
SLOWEST = 0.043  # m/s
PREVIOUS = np.array([0.5, -0.5, 1.2])  # m, K_E


def item(frame=M.MAV_FRAME_LOCAL_NED, command=M.MAV_CMD_NAV_WAYPOINT, p2=0.0, p4=NAN, x=0, y=0, z=-1.0):
    return StoredItem(0, frame, command, 0, 1, 0.0, p2, 0.0, p4, x, y, z)


def test_a_local_ned_item_is_in_1e_4_m_from_k_e_origin():
    np.testing.assert_allclose(item_position(item(x=10000, y=-5000, z=-1.5), PREVIOUS, ORIGIN, 0.2),
                               [-0.5, 1.0, 1.5])


def test_a_global_item_takes_lat_lon_and_altitude_amsl_or_above_home():
    lat, lon, _ = ORIGIN.to_global([1.0, 2.0, 0.0])
    x, y = round(lat * 1e7), round(lon * 1e7)
    amsl = item_position(item(M.MAV_FRAME_GLOBAL_INT, x=x, y=y, z=ORIGIN.alt_m + 1.5), PREVIOUS, ORIGIN, 0.2)
    np.testing.assert_allclose(amsl, [1.0, 2.0, 1.5], atol=0.01)  # 1e-7 deg is 1.1 cm of latitude
    relative = item_position(item(M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x=x, y=y, z=1.5), PREVIOUS, ORIGIN, 0.2)
    np.testing.assert_allclose(relative, [1.0, 2.0, 1.7], atol=0.01)


def test_a_global_item_at_lat_lon_zero_keeps_the_previous_east_and_north():
    np.testing.assert_allclose(item_position(item(M.MAV_FRAME_GLOBAL_RELATIVE_ALT, z=2.0), PREVIOUS, ORIGIN, 0.2),
                               [0.5, -0.5, 2.2])


@pytest.mark.parametrize("stored, result", [
    (item(M.MAV_FRAME_GLOBAL_INT, x=91 * 10**7), M.MAV_MISSION_INVALID_PARAM5_X),
    (item(M.MAV_FRAME_GLOBAL_INT, y=-181 * 10**7), M.MAV_MISSION_INVALID_PARAM6_Y),
    (item(z=NAN), M.MAV_MISSION_INVALID_PARAM7),
    (item(p2=math.inf), M.MAV_MISSION_INVALID_PARAM2),
    (item(p4=361.0), M.MAV_MISSION_INVALID_PARAM4),
    (item(command=M.MAV_CMD_DO_CHANGE_SPEED, p2=0.01), M.MAV_MISSION_INVALID_PARAM2),
    (item(command=M.MAV_CMD_DO_CHANGE_SPEED, p2=math.inf), M.MAV_MISSION_INVALID_PARAM2),
])
def test_numbers_an_item_cannot_take_are_its_invalid_param_result_with_a_reason(stored, result):
    got, why = parameter_error(stored, SLOWEST)
    assert got == result and why


@pytest.mark.parametrize("stored", [
    item(x=91 * 10**7),  # LOCAL_NED: x is metres, not a latitude
    item(p2=0.3, p4=-90.0),
    item(command=M.MAV_CMD_DO_CHANGE_SPEED, p2=-1.0),  # -1: no change
    item(command=M.MAV_CMD_DO_CHANGE_SPEED, p2=0.5),
    item(command=M.MAV_CMD_NAV_DELAY, z=NAN),  # no position: its numbers are not read
])
def test_numbers_an_item_can_take_are_accepted(stored):
    assert parameter_error(stored, SLOWEST) == (M.MAV_MISSION_ACCEPTED, "")
