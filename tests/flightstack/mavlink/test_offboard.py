"""Offboard setpoints (flightstack/mavlink/offboard.py): SET_POSITION_TARGET_LOCAL_NED's position, velocity
and yaw in K_E as its type_mask selects them, LOCAL_OFFSET_NED from the reference, a yaw beyond 2 pi refused."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.offboard import FRAMES, Setpoint, setpoint_from_mavlink

MAV = M.MAVLink(None)
POSITION_ONLY = 0b110111111000  # type_mask: position used; velocity, acceleration, yaw and yaw rate ignored
VELOCITY_AND_YAW = 0b100111000111  # velocity and yaw used
REFERENCE = np.array([0.5, -0.5, 1.0])  # m, K_E


def target(mask, frame=M.MAV_FRAME_LOCAL_NED, position=(1.0, 2.0, -1.5), velocity=(0.0, 0.0, 0.0), yaw=0.0):
    return MAV.set_position_target_local_ned_encode(0, 1, 1, frame, mask, *position, *velocity, 0, 0, 0, yaw, 0)


def test_a_position_setpoint_is_in_k_e_without_velocity_or_yaw():
    setpoint = setpoint_from_mavlink(target(POSITION_ONLY), REFERENCE)
    assert isinstance(setpoint, Setpoint) and setpoint.velocity is None and setpoint.yaw is None
    np.testing.assert_allclose(setpoint.position, [2.0, 1.0, 1.5])


def test_a_local_offset_position_counts_from_the_reference():
    setpoint = setpoint_from_mavlink(target(POSITION_ONLY, M.MAV_FRAME_LOCAL_OFFSET_NED, (0.1, 0.2, -0.3)), REFERENCE)
    np.testing.assert_allclose(setpoint.position, REFERENCE + [0.2, 0.1, 0.3])
    assert set(FRAMES) == {M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED}


def test_a_velocity_and_yaw_setpoint_converts_both_and_a_nan_yaw_keeps_the_yaw():
    setpoint = setpoint_from_mavlink(target(VELOCITY_AND_YAW, velocity=(0.3, 0.0, -0.1), yaw=math.pi / 2), REFERENCE)
    assert setpoint.position is None
    np.testing.assert_allclose(setpoint.velocity, [0.0, 0.3, 0.1])
    assert setpoint.yaw == pytest.approx(0.0)  # facing east
    assert setpoint_from_mavlink(target(VELOCITY_AND_YAW, yaw=math.nan), REFERENCE).yaw is None


@pytest.mark.parametrize("yaw", [7.0, -7.0, math.inf])
def test_a_yaw_beyond_2_pi_is_refused(yaw):
    assert setpoint_from_mavlink(target(VELOCITY_AND_YAW, yaw=yaw), REFERENCE) == f"yaw {yaw} rad"
