"""The telemetry table: every stream's message id, default rate and builder, in the order a link sends them
when several are due in one control period. SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM change a link's
rates (flightstack/mavlink/links.py); REQUEST_MESSAGE builds any of them once."""

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.telemetry import attitude, control, mission, position, sensors, status

if TYPE_CHECKING:
    from flightstack.mavlink.endpoint import VehicleEndpoint


@dataclass(frozen=True)
class Stream:
    message_id: int
    rate_hz: float | None  # default rate; None: sent on request only
    build: Callable[["VehicleEndpoint"], object | None]  # the message now, or None while there is nothing to say


STREAMS = (
    Stream(M.MAVLINK_MSG_ID_HEARTBEAT, 1.0, status.heartbeat),
    Stream(M.MAVLINK_MSG_ID_SYS_STATUS, 2.0, status.sys_status),
    Stream(M.MAVLINK_MSG_ID_ATTITUDE, 20.0, attitude.attitude),
    Stream(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 20.0, attitude.attitude_quaternion),
    Stream(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10.0, position.local_position),
    Stream(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0, position.global_position),
    Stream(M.MAVLINK_MSG_ID_GPS_RAW_INT, 2.0, position.gps_raw),
    Stream(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 2.0, status.extended_sys_state),
    Stream(M.MAVLINK_MSG_ID_HOME_POSITION, 0.5, position.home_position),
    Stream(M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0.2, position.gps_global_origin),
    Stream(M.MAVLINK_MSG_ID_BATTERY_STATUS, 1.0, status.battery_status),
    Stream(M.MAVLINK_MSG_ID_VFR_HUD, 4.0, position.vfr_hud),
    Stream(M.MAVLINK_MSG_ID_HIGHRES_IMU, 10.0, sensors.highres_imu),
    Stream(M.MAVLINK_MSG_ID_ESTIMATOR_STATUS, 1.0, sensors.estimator_status),
    Stream(M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 2.0, control.servo_output_raw),
    Stream(M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS, 2.0, control.actuator_output_status),
    Stream(M.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0, mission.mission_current),
    Stream(M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 10.0, control.position_target),
    Stream(M.MAVLINK_MSG_ID_ATTITUDE_TARGET, 10.0, control.attitude_target),
    Stream(M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT, 10.0, control.measured_thrust),  # THR_MEAS
    Stream(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, None, status.autopilot_version),
)
BY_ID = {stream.message_id: stream for stream in STREAMS}

#: Default telemetry, message id -> rate (Hz); SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM change them.
DEFAULT_RATES_HZ = {stream.message_id: stream.rate_hz for stream in STREAMS if stream.rate_hz is not None}

#: REQUEST_DATA_STREAM's legacy groups (as ArduPilot maps them).
STREAM_GROUPS = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_HIGHRES_IMU,),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                                        M.MAVLINK_MSG_ID_MISSION_CURRENT, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS),
}
