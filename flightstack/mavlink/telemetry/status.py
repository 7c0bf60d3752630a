"""Status streams: HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, BATTERY_STATUS, and AUTOPILOT_VERSION (on request)."""

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as M

from flightstack import geofence
from flightstack.commander import LandedState
from flightstack.mavlink import modes
from flightstack.mavlink.numbers import INT16, clamped

if TYPE_CHECKING:
    from flightstack.mavlink.endpoint import VehicleEndpoint

CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
SOFTWARE_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0, release (PX4's encoding)
#: SYS_STATUS's present sensors. The positioning system's attitude is the heading source, reported as the
#: magnetometer (MAVSDK's health_all_ok needs a healthy one, as PX4 reports); the room is the geofence.
SENSOR_BITS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
               | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
               | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_GEOFENCE | M.MAV_SYS_STATUS_PREARM_CHECK)
_LANDED = {LandedState.ON_GROUND: M.MAV_LANDED_STATE_ON_GROUND, LandedState.IN_AIR: M.MAV_LANDED_STATE_IN_AIR,
           LandedState.TAKEOFF: M.MAV_LANDED_STATE_TAKEOFF, LandedState.LANDING: M.MAV_LANDED_STATE_LANDING}


def heartbeat(ep: "VehicleEndpoint"):
    c = ep.commander
    status = M.MAV_STATE_ACTIVE if c.armed else M.MAV_STATE_STANDBY
    if c.failsafe:
        status = M.MAV_STATE_CRITICAL
    return ep.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, modes.base_mode(c.armed),
                                   modes.custom_mode(c.mode), status)


def enabled_bits(ep: "VehicleEndpoint") -> int:
    """SENSOR_BITS but the geofence while GF_ACTION is 0 (PX4: present, not enabled)."""
    if ep.stack.params["GF_ACTION"] == geofence.ACTION_NONE:
        return SENSOR_BITS & ~M.MAV_SYS_STATUS_GEOFENCE
    return SENSOR_BITS


def health_bits(ep: "VehicleEndpoint") -> int:
    c, st = ep.commander, ep.stack
    healthy = M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    if c.pose_age_s() <= st.params["FS_POS_TIMEOUT"]:
        healthy |= M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    if st.estimate is not None:
        healthy |= M.MAV_SYS_STATUS_AHRS
    healthy |= M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    if st.battery_voltage is None or st.battery_voltage >= st.params["BAT_LOW_V"]:
        healthy |= M.MAV_SYS_STATUS_SENSOR_BATTERY
    if c.armed or c.prearm_failure() is None:
        healthy |= M.MAV_SYS_STATUS_PREARM_CHECK
    if st.estimate is None or c.fence().violation(st.estimate.position) is None:
        healthy |= M.MAV_SYS_STATUS_GEOFENCE  # unhealthy: breached (MAVProxy says "fence breach")
    return healthy


def battery_remaining(ep: "VehicleEndpoint") -> int:
    """Charge left (%) of the 4-cell battery, linear in cell voltage from 3.3 V (0) to 4.2 V (100); -1: unknown."""
    v = ep.stack.battery_voltage
    if v is None:
        return -1
    cell = v / 4.0
    return clamped((cell - 3.3) / (4.2 - 3.3) * 100.0, 0, 100, -1)


def sys_status(ep: "VehicleEndpoint"):
    st = ep.stack
    mv = clamped(st.battery_voltage * 1000, 0, 65534, 65535) if st.battery_voltage is not None else 65535
    ca = clamped(st.battery_current * 100, *INT16, -1) if st.battery_current is not None else -1
    return ep.mav.sys_status_encode(SENSOR_BITS, enabled_bits(ep), health_bits(ep), 0, mv, ca,
                                    battery_remaining(ep), *ep.rejects.sys_status_fields())


def extended_sys_state(ep: "VehicleEndpoint"):
    return ep.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, _LANDED[ep.commander.landed_state])


def battery_status(ep: "VehicleEndpoint"):
    st = ep.stack
    if st.battery_voltage is None:
        return None
    cell_mv = clamped(st.battery_voltage * 1000 / 4, 0, 65534, 65535)
    cells = [cell_mv] * 4 + [65535] * 6
    current = clamped(st.battery_current * 100, *INT16, -1) if st.battery_current is not None else -1
    return ep.mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, cells,
                                        current, -1, -1, battery_remaining(ep))


def autopilot_version(ep: "VehicleEndpoint"):
    uid = 0x5155_4144_0000_0000 | ep.system_id  # "QUAD" + system id
    return ep.mav.autopilot_version_encode(CAPABILITIES, SOFTWARE_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                           0x1209, 0x0001, uid, [0] * 18)
