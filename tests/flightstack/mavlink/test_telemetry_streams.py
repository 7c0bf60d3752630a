"""The telemetry table (flightstack/mavlink/telemetry/streams.py): every stream builds the message of its id,
the default rates are those the README promises, the legacy groups name streams of the table, and before the
first pose the streams that report the estimate say nothing."""

import pytest
from pymavlink.dialects.v20 import common as M
from vehicle_rig import Rig, hover

from flightstack.mavlink.telemetry.streams import BY_ID, DEFAULT_RATES_HZ, STREAM_GROUPS, STREAMS


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


def test_the_default_rates_and_the_on_request_only_stream():
    assert DEFAULT_RATES_HZ == {
        M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 2.0, M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
        M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20.0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0, M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0, M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.2, M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0, M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
        M.MAVLINK_MSG_ID_HIGHRES_IMU: 10.0, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
        M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 2.0, M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 2.0,
        M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
        M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 10.0}
    assert [s.message_id for s in STREAMS if s.rate_hz is None] == [M.MAVLINK_MSG_ID_AUTOPILOT_VERSION]
    assert len(BY_ID) == len(STREAMS)
    assert {mid for group in STREAM_GROUPS.values() for mid in group} <= set(DEFAULT_RATES_HZ)


def test_in_flight_every_stream_builds_the_message_of_its_id(rig):
    hover(rig)
    for stream in STREAMS:
        msg = stream.build(rig.vehicle.endpoint)
        assert msg is not None and msg.get_msgId() == stream.message_id, stream


def test_before_the_first_pose_the_estimate_streams_say_nothing(rig):
    silent = {M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
              M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_HOME_POSITION,
              M.MAVLINK_MSG_ID_VFR_HUD, M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS,
              M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
              M.MAVLINK_MSG_ID_ATTITUDE_TARGET, M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT}
    built = {s.message_id: s.build(rig.vehicle.endpoint) for s in STREAMS}
    assert {mid for mid, msg in built.items() if msg is None} == silent
