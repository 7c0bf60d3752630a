"""External poses (flightstack/mavlink/external_pose.py): VISION_POSITION_ESTIMATE and ATT_POS_MOCAP in K_E,
their covariance's variances, and the refusals (not finite, not a unit quaternion, outside the room)."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.external_pose import (
    ExternalPose,
    from_att_pos_mocap,
    from_vision_position_estimate,
    pose_variance_from_mavlink,
)

NAN = math.nan
MAV = M.MAVLink(None)
NO_COVARIANCE = [NAN] + [0.0] * 20


def vision(x, y, z, roll=0.0, pitch=0.0, yaw=0.0, covariance=NO_COVARIANCE):
    return MAV.vision_position_estimate_encode(0, x, y, z, roll, pitch, yaw, covariance)


def mocap(q, x=1.0, y=2.0, z=-1.5):
    return MAV.att_pos_mocap_encode(0, q, x, y, z, NO_COVARIANCE)


def test_mavlink_covariance_converts_to_k_e_and_unknown_is_none():
    full = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])  # NED x, y, z; FRD roll, pitch, yaw
    full[0, 1] = full[1, 0] = 0.5
    upper = full[np.triu_indices(6)]
    # ENU x is NED y (east), ENU y is NED x (north), up is -down; roll, pitch, yaw variances are unchanged
    np.testing.assert_allclose(pose_variance_from_mavlink(upper), [2.0, 1.0, 3.0, 4.0, 5.0, 6.0])
    assert pose_variance_from_mavlink(NO_COVARIANCE) is None  # MAVLink's "unknown"
    assert pose_variance_from_mavlink([0.0] * 21) is None  # what senders that fill nothing send


def test_a_vision_pose_in_ned_is_its_pose_in_k_e_with_its_time_and_variances():
    """1 m north, 2 m east, 1.5 m up, facing east (NED yaw pi/2), pitched 0.1 rad nose up (FRD)."""
    upper = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])[np.triu_indices(6)]
    pose = from_vision_position_estimate(vision(1.0, 2.0, -1.5, 0.0, 0.1, math.pi / 2, upper), 7_000_000)
    assert isinstance(pose, ExternalPose) and pose.time_ns == 7_000_000
    np.testing.assert_allclose(pose.position, [2.0, 1.0, 1.5])
    np.testing.assert_allclose(pose.attitude, [0.0, -0.1, 0.0], atol=1e-12)  # ENU yaw 0 is east, FLU pitch
    np.testing.assert_allclose(pose.variance, [2.0, 1.0, 3.0, 4.0, 5.0, 6.0])
    assert from_vision_position_estimate(vision(1.0, 2.0, -1.5), 0).variance is None


@pytest.mark.parametrize("position, why", [((1e12, 0.0, -1.0), "outside the room"),
                                           ((0.0, 0.0, -6.0), "outside the room"),
                                           ((NAN, 0.0, -1.0), "not a finite point")])
def test_a_vision_pose_not_finite_or_more_than_1_m_outside_the_room_is_refused(position, why):
    assert why in from_vision_position_estimate(vision(*position), 0)
    assert isinstance(from_vision_position_estimate(vision(0.0, 3.9, -4.9), 0), ExternalPose)  # 0.9 m out: kept


def test_a_vision_pose_with_an_angle_beyond_2_pi_or_nan_is_refused():
    assert from_vision_position_estimate(vision(0.0, 0.0, -1.0, roll=7.0), 0).startswith("attitude")
    assert from_vision_position_estimate(vision(0.0, 0.0, -1.0, pitch=NAN), 0).startswith("attitude")


def test_a_mocap_pose_takes_a_near_unit_quaternion_normalised_and_refuses_others():
    pose = from_att_pos_mocap(mocap([1.02, 0.0, 0.0, 0.0]), 5)  # facing north, 2 % long
    np.testing.assert_allclose(pose.position, [2.0, 1.0, 1.5])
    np.testing.assert_allclose(pose.attitude, [0.0, 0.0, math.pi / 2], atol=1e-12)
    assert from_att_pos_mocap(mocap([2.0, 0.0, 0.0, 0.0]), 5) == "quaternion of norm 2"
    assert from_att_pos_mocap(mocap([NAN, 0.0, 0.0, 0.0]), 5) == "quaternion of norm nan"
    assert "outside the room" in from_att_pos_mocap(mocap([1.0, 0.0, 0.0, 0.0], x=50.0), 5)
