"""The indoor geofence (flightstack/geofence.py): the box and its limits as pure checks, then in process
(tests/flightstack/vehicle_rig.py) the commander refusing targets outside it and enforcing it in flight
(GF_ACTION), and SYS_STATUS reporting it and the other health bits MAVSDK's health_all_ok reads."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from vehicle_rig import POSITION_ONLY, Rig, hover, upload_mission

from flightstack.geofence import Geofence, outside_room
from flightstack.mavlink.telemetry.status import sys_status
from flightstack.params import ParamRegistry
from frames.ned import GeoOrigin, enu_to_ned

NAN = math.nan
LOCAL = M.MAV_FRAME_LOCAL_NED


# ----- the box -----

def test_the_default_fence_is_the_room_less_0_3_m_at_the_walls_and_the_ceiling():
    fence = Geofence.from_params(ParamRegistry())
    assert fence.low.tolist() == [-2.7, -2.7, 0.0]
    assert fence.high.tolist() == pytest.approx([2.7, 2.7, 3.7])
    assert fence.violation([2.69, -2.69, 3.69]) is None
    assert "x = 2.71" in fence.violation([2.71, 0.0, 1.0])
    assert "z = 3.71" in fence.violation([0.0, 0.0, 3.71])
    assert fence.violation([0.0, 0.0, -0.01]) is not None
    assert fence.violation([NAN, 0.0, 1.0]) == "not a finite point"
    assert fence.violation([0.0, 0.0, 0.08]) is None  # standing on the floor is inside
    assert "lowest target height" in fence.target_violation([0.0, 0.0, 0.1])
    assert fence.clamp_target([5.0, -9.0, 0.0]).tolist() == pytest.approx([2.7, -2.7, 0.2])


def test_the_distance_limits_count_from_home():
    registry = ParamRegistry()
    registry.set("GF_MAX_HOR_DIST", 1.0)
    registry.set("GF_MAX_VER_DIST", 1.5)
    fence = Geofence.from_params(registry, home=np.array([1.0, 1.0, 0.08]))
    assert fence.violation([1.6, 1.6, 1.0]) is None  # 0.85 m away
    assert "GF_MAX_HOR_DIST" in fence.violation([1.8, 1.8, 1.0])
    assert "GF_MAX_VER_DIST" in fence.violation([1.0, 1.0, 1.7])
    clamped = fence.clamp_target([3.0, 1.0, 3.0])
    assert clamped.tolist() == pytest.approx([2.0, 1.0, 1.58])


def test_outside_room_allows_the_slack_only():
    assert outside_room([3.9, 0.0, 1.0], 1.0) is None
    assert outside_room([4.1, 0.0, 1.0], 1.0) is not None
    assert outside_room([0.0, 0.0, 1e12], 1.0) is not None
    assert outside_room([0.0, NAN, 1.0], 1.0) == "not a finite point"


# ----- refusals in process -----

@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    assert r.vehicle.endpoint.handler_errors == 0
    r.close()


def texts_with(rig: Rig, since: float, words: str) -> list[str]:
    return [text for _, _, text in rig.texts(since) if words in text]


def test_a_mission_leaving_the_fence_is_refused_at_upload_with_mission_denied(rig):
    """A waypoint 2.9 m east (0.2 m past the fence) and one 3.8 m up: MAV_MISSION_DENIED with a STATUSTEXT
    naming the axis; 2.6 m east is stored."""
    rig.run(1.0)
    since = rig.t
    wp = (LOCAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN)
    assert upload_mission(rig, [wp + (0, 29_000, -1.5)]) == M.MAV_MISSION_DENIED  # LOCAL_NED y = east, 1e-4 m
    assert upload_mission(rig, [wp + (0, 0, -3.8)]) == M.MAV_MISSION_DENIED
    assert texts_with(rig, since, "x = 2.90 m outside the room's fence")
    assert texts_with(rig, since, "z = 3.80 m outside the room's fence")
    assert upload_mission(rig, [wp + (0, 26_000, -1.5)]) == M.MAV_MISSION_ACCEPTED


def test_a_take_off_above_the_fence_is_denied(rig):
    """NAV_MAX_ALT raised to 5 m: a 3.7 m take-off passes it but ends above the fence (3.7 m): DENIED."""
    rig.run(3.0)
    rig.set_param("NAV_MAX_ALT", 5.0)
    since = rig.t
    reply = rig.command_int(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, z=3.7)
    assert rig.acks(reply, M.MAV_CMD_NAV_TAKEOFF) == [M.MAV_RESULT_DENIED]
    assert texts_with(rig, since, "outside the room's fence")
    assert not rig.stack.armed


def test_a_reposition_and_offboard_setpoints_past_the_fence_are_refused(rig):
    """Hovering: DO_REPOSITION to 2.9 m north is DENIED; offboard setpoints there are refused and OFFBOARD
    is DENIED; the vehicle stays within 10 cm."""
    where = hover(rig)
    since = rig.t
    lat, lon, _ = GeoOrigin().to_global(np.array([0.0, 2.9, 0.0]))
    reply = rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 0, 0, NAN,
                            round(lat * 1e7), round(lon * 1e7), NAN)
    assert rig.acks(reply, M.MAV_CMD_DO_REPOSITION) == [M.MAV_RESULT_DENIED]
    assert texts_with(rig, since, "y = 2.90 m outside the room's fence")
    ned = enu_to_ned(np.array([0.0, 2.9, 1.0]))
    rig.hooks.append(lambda r: r.send(r.gcs.set_position_target_local_ned_encode(
        0, 1, 1, LOCAL, POSITION_ONLY, *ned, 0, 0, 0, 0, 0, 0, 0, 0)))
    rig.run(0.3)
    assert rig.acks(rig.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0), M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_DENIED]
    assert texts_with(rig, since, "offboard setpoint refused")
    rig.run(2.0)
    assert np.linalg.norm(rig.true_pos - where) < 0.1


# ----- enforcement -----

def _pushed_out(rig: Rig, action: int) -> float:
    """Hover 0.4 m inside the east fence, then a push: 1.5 V more on one motor and less on the opposite one
    for 0.4 s (the vehicle tilts and accelerates east as a real one would, its IMU seeing it), carrying it
    about 0.6 m east. Returns when the push ended."""
    rig.set_param("GF_ACTION", action)
    hover(rig)
    lat, lon, _ = GeoOrigin().to_global(np.array([2.3, 0.0, 0.0]))
    reply = rig.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 0, 0, NAN,
                            round(lat * 1e7), round(lon * 1e7), NAN)
    assert rig.acks(reply, M.MAV_CMD_DO_REPOSITION) == [M.MAV_RESULT_ACCEPTED]
    rig.run_until(lambda: abs(rig.true_pos[0] - 2.3) < 0.02 and abs(rig.world.state[3]) < 0.02, 20, "at 2.3 m")
    stacks, row = rig.stack.fleet, rig.stack.row  # the push: added to what the flight stack commands
    control = stacks.step

    def pushed(indices=None):
        control(indices)
        stacks.volts[row] += np.array([-1.5, 0.0, 1.5, 0.0])

    stacks.step = pushed
    rig.run(0.4)
    stacks.step = control
    return rig.t


def test_a_vehicle_pushed_out_of_the_fence_holds_inside_it(rig):
    """GF_ACTION = 2: the push carries the vehicle past 2.7 m; a CRITICAL "geofence breached ... hold
    inside", SYS_STATUS's geofence bit unhealthy during the breach, the vehicle back inside within 3 s and
    holding (HOLD) 0.2 m inside the fence, healthy again."""
    pushed = _pushed_out(rig, 2)
    rig.run_until(lambda: rig.stack.estimate.position[0] > 2.7, 2, "breach")
    rig.run(0.6)
    breached = texts_with(rig, pushed, "geofence breached")
    assert len(breached) == 1 and "hold inside" in breached[0]
    unhealthy = [m for t, m in rig.of("SYS_STATUS", pushed) if not m.onboard_control_sensors_health
                 & M.MAV_SYS_STATUS_GEOFENCE]
    assert unhealthy
    rig.run_until(lambda: rig.true_pos[0] < 2.7, 3, "back inside")
    rig.run(5.0)
    assert rig.commander.mode.value == "HOLD" and rig.stack.armed
    assert rig.true_pos[0] == pytest.approx(2.5, abs=0.05)
    assert rig.of("SYS_STATUS")[-1][1].onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    assert len(texts_with(rig, pushed, "geofence breached")) == 1


def test_a_vehicle_pushed_out_of_the_fence_lands_with_gf_action_5(rig):
    """GF_ACTION = 5: the breach lands the vehicle (mode LAND), which disarms on the floor within 15 s."""
    pushed = _pushed_out(rig, 5)
    rig.run_until(lambda: rig.commander.mode.value == "LAND", 3, "landing")
    assert "landing" in texts_with(rig, pushed, "geofence breached")[0]
    rig.run_until(lambda: not rig.stack.armed, 15, "landed")


# ----- health -----

def test_sys_status_reports_what_mavsdk_health_all_ok_needs_once_ready(rig):
    """MAVSDK's health_all_ok (telemetry_impl.cpp, process_sys_status): gyro, accelerometer and magnetometer
    present and healthy, GPS (global and local position) present and healthy, PREARM_CHECK healthy, and a
    HOME_POSITION. Here the magnetometer is the positioning system's heading; the geofence is present,
    enabled and healthy (MAVProxy prints "fence breach" when it is not). Once the estimator has converged
    (about 3 s) all hold; before the first pose the heading and position bits are unhealthy."""
    before = sys_status(rig.vehicle.endpoint)  # no step yet: no pose
    assert not before.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_3D_MAG
    rig.run(4.0)
    status = rig.of("SYS_STATUS")[-1][1]
    needed = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
              | M.MAV_SYS_STATUS_SENSOR_GPS)
    assert status.onboard_control_sensors_present & needed == needed
    assert status.onboard_control_sensors_health & needed == needed
    assert status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    fence = M.MAV_SYS_STATUS_GEOFENCE
    assert status.onboard_control_sensors_present & fence and status.onboard_control_sensors_enabled & fence
    assert status.onboard_control_sensors_health & fence
    assert rig.of("HOME_POSITION")
    rig.set_param("GF_ACTION", 0)
    rig.run(1.0)
    assert not rig.of("SYS_STATUS")[-1][1].onboard_control_sensors_enabled & fence
