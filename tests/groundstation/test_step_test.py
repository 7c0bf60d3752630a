"""The tuning panel's step-test helper (groundstation/step_test.py) as the state machine it is, time passed
in: the lead at the start point, the mode request once, the step, the recording, the response of the stepped
axis from telemetry series and its metrics, and the setpoint message in NED."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from groundstation.step_test import LEAD_S, MODE_REQUEST_AFTER_S, POSITION_AND_YAW, StepTest, position_target_message

START = np.array([1.0, 2.0, 1.0])  # m, K_E


def z_step(record_s: float = 4.0) -> StepTest:
    return StepTest("z", 0.5, START, 0.3, started_s=10.0, record_s=record_s)


@pytest.mark.parametrize("axis, size", [("roll", 0.5), ("z", 0.0), ("z", math.nan), ("x", math.inf)])
def test_an_unknown_axis_or_a_step_that_is_not_finite_and_non_zero_is_refused(axis, size):
    with pytest.raises(ValueError):
        StepTest(axis, size, START, 0.0, 0.0)


def test_the_lead_holds_the_start_asks_for_offboard_once_then_steps_and_records():
    test = z_step()
    position, yaw = test.setpoint()
    np.testing.assert_array_equal(position, START)
    assert yaw == 0.3 and test.active and test.phase == "lead"
    assert not test.wants_mode_request(10.0 + MODE_REQUEST_AFTER_S - 0.01)
    assert test.wants_mode_request(10.0 + MODE_REQUEST_AFTER_S)
    assert not test.wants_mode_request(10.5)  # once
    test.advance(10.0 + LEAD_S - 0.01, 100.0)
    assert test.phase == "lead"
    test.advance(10.0 + LEAD_S, 101.5)
    assert test.phase == "stepped" and test.step_vehicle_s == 101.5
    position, yaw = test.setpoint()
    np.testing.assert_allclose(position, START + [0.0, 0.0, 0.5])
    assert yaw == 0.3
    test.advance(10.0 + LEAD_S + 3.99, 105.0)
    assert test.phase == "stepped"
    test.advance(10.0 + LEAD_S + 4.0, 105.5)
    assert test.phase == "done" and not test.active


def test_a_yaw_step_turns_in_place_and_an_aborted_test_is_inactive_with_its_reason():
    test = StepTest("yaw", -0.4, START, 3.0, started_s=0.0)
    test.advance(LEAD_S, 20.0)
    position, yaw = test.setpoint()
    np.testing.assert_array_equal(position, START)
    assert yaw == pytest.approx(2.6)
    test.abort("mode left OFFBOARD")
    assert test.phase == "aborted" and test.note == "mode left OFFBOARD" and not test.active


def test_a_yaw_response_is_unwrapped_around_the_start_yaw():
    """Telemetry yaw wraps at +-pi; a step from 3.0 rad to 3.4 rad reads as continuous."""
    test = StepTest("yaw", 0.4, START, 3.0, started_s=0.0)
    angles = [3.0, 3.1, 3.2 - 2 * math.pi, 3.4 - 2 * math.pi]
    series = {"attitude": [(k * 0.1, (0.0, 0.0, a)) for k, a in enumerate(angles)], "position": []}
    t, y, initial, target = test.response(series)
    np.testing.assert_allclose(t, [0.0, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(y, [3.0, 3.1, 3.2, 3.4])
    assert (initial, target) == (3.0, pytest.approx(3.4))


def test_a_first_order_response_has_its_rise_time_no_overshoot_and_its_settling_time():
    """z from 1.0 m to 1.5 m as 1 - exp(-t / 0.5 s), sampled at 100 Hz from the lead: rise (10-90 %) is
    0.5 ln 9 = 1.10 s, 5 % settling 0.5 ln 20 = 1.50 s, no overshoot, the final error under 1 mm."""
    test = z_step(record_s=6.0)
    test.advance(10.0 + LEAD_S, 50.0)
    t = np.arange(48.0, 56.0, 0.01)
    z = 1.0 + 0.5 * np.where(t >= 50.0, 1.0 - np.exp(-(t - 50.0) / 0.5), 0.0)
    series = {"position": [(tk, (1.0, 2.0, zk)) for tk, zk in zip(t, z)], "attitude": []}
    metrics = test.analyse(series)
    assert metrics is test.metrics
    assert metrics.rise_time_s == pytest.approx(0.5 * math.log(9), abs=0.01)
    assert metrics.settling_time_s == pytest.approx(0.5 * math.log(20), abs=0.01)
    assert metrics.overshoot_pct == 0.0 and abs(metrics.final_error) < 1e-3


def test_the_setpoint_message_is_the_k_e_point_and_yaw_in_ned_with_position_and_yaw_used():
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = position_target_message(mav, 3, START, 0.0, time_boot_ms=2**32 + 5)
    parsed = M.MAVLink(None).parse_buffer(msg.pack(mav))[0]
    assert (parsed.target_system, parsed.target_component, parsed.coordinate_frame) == (3, 1, M.MAV_FRAME_LOCAL_NED)
    assert parsed.type_mask == POSITION_AND_YAW and parsed.time_boot_ms == 5
    np.testing.assert_allclose((parsed.x, parsed.y, parsed.z), (2.0, 1.0, -1.0))  # north, east, down
    assert parsed.yaw == pytest.approx(math.pi / 2)  # ENU yaw 0 faces east
