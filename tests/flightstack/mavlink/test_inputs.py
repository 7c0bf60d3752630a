"""Bad input to the vehicle, in process (tests/flightstack/vehicle_rig.py): each case a fuzzer or a hostile
client found (far repositions, NaN setpoints, absurd poses, NaN command parameters, non-ASCII parameter
names, impossible missions, model parameters in flight) is refused with the answer the MAVLink spec names
and a STATUSTEXT, and the vehicle flies on; no handler raises (VehicleEndpoint.handler_errors)."""

import math
import tracemalloc

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from vehicle_rig import POSITION_ONLY, Rig, hover, upload_mission

from flightstack.mission import MissionItem
from flightstack.params import ParamError, ParamRegistry
from frames.ned import enu_to_ned, euler_enu_to_ned

NAN, INF = math.nan, math.inf
LOCAL = M.MAV_FRAME_LOCAL_NED
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
VELOCITY_ONLY = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    assert r.vehicle.endpoint.handler_errors == 0
    r.close()


def still_hovering(rig: Rig, where: np.ndarray, seconds: float = 2.0, tolerance: float = 0.1) -> None:
    """Telemetry goes on (GLOBAL_POSITION_INT every 0.1 s) and the vehicle stays within `tolerance` (m)."""
    since = rig.t
    for _ in range(int(seconds * 100)):
        rig.step()
        assert np.linalg.norm(rig.true_pos - where) < tolerance, rig.true_pos
    assert len(rig.of("GLOBAL_POSITION_INT", since)) >= 10 * seconds - 1
    assert rig.stack.armed


def refused(rig: Rig, since: float, words: str) -> bool:
    return any(words in text for _, _, text in rig.texts(since))


# ----- 1: far repositions and far mission items -----

def test_a_reposition_to_1e30_m_is_denied_at_once_without_growing_memory(rig):
    """DO_REPOSITION with param7 = 1e30 (COMMAND_LONG) and lat/lon of 1e30 deg: DENIED within the same
    call, STATUSTEXT with the reason, memory grows by less than 1 MB (the leg planner used to build 1e30 /
    0.4 waypoints); the vehicle hovers on."""
    where = hover(rig)
    since = rig.t
    tracemalloc.start()
    reply = rig.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, NAN, NAN, 1e30)
    reply += rig.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, 1e30, 1e30, NAN)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert rig.acks(reply, M.MAV_CMD_DO_REPOSITION) == [M.MAV_RESULT_DENIED] * 2
    assert peak < 1e6
    assert refused(rig, since, "outside the room's fence") and refused(rig, since, "out of range")
    still_hovering(rig, where)


def test_a_mission_with_a_far_item_is_refused_at_upload_and_at_mission_start(rig):
    """A LOCAL_NED waypoint 1e30 m down (z = -1e30) is MAV_MISSION_DENIED at upload. A far item given to
    the commander directly (as a mission stored before a fence change would be) is refused by
    MISSION_START with the reason instead of hanging the loop."""
    where = hover(rig)
    since = rig.t
    assert upload_mission(rig, [(LOCAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 0, 0, -1e30)]) == M.MAV_MISSION_DENIED
    assert refused(rig, since, "mission refused: item 0")
    rig.commander.set_mission([MissionItem.waypoint(0.0, 0.0, 1e30, 0.0, 0)])
    reply = rig.command(M.MAV_CMD_MISSION_START, 0, 0)
    assert rig.acks(reply, M.MAV_CMD_MISSION_START) == [M.MAV_RESULT_DENIED]
    assert refused(rig, since, "mission start denied: mission item 0")
    still_hovering(rig, where)


# ----- 2: NaN and inf offboard setpoints -----

@pytest.mark.parametrize("bad", [NAN, INF, -INF])
def test_offboard_setpoints_with_nan_or_inf_are_refused_and_the_vehicle_holds(rig, bad):
    """Position setpoints with a bad x, velocity setpoints with a bad vx: refused (one STATUSTEXT a second,
    not one per message), no traceback, OFFBOARD DENIED because no valid setpoint streams; the state stays
    finite, VFR_HUD keeps coming. A good position with a NaN yaw is flown, keeping the yaw."""
    where = hover(rig)
    since = rig.t
    ned = enu_to_ned(where)
    for _ in range(50):
        rig.send(rig.gcs.set_position_target_local_ned_encode(0, 1, 1, LOCAL, POSITION_ONLY, bad, ned[1], ned[2],
                                                              0, 0, 0, 0, 0, 0, 0.0, 0))
        rig.send(rig.gcs.set_position_target_local_ned_encode(0, 1, 1, LOCAL, VELOCITY_ONLY, 0, 0, 0, bad, 0, 0,
                                                              0, 0, 0, 0, 0))
        rig.step()
    texts = [text for _, _, text in rig.texts(since) if "offboard setpoint refused" in text]
    assert 1 <= len(texts) <= 2
    reply = rig.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert rig.acks(reply, M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_DENIED]
    assert np.isfinite(rig.stack.estimate.position).all()
    assert rig.of("VFR_HUD", rig.t - 0.5)
    yaw = rig.stack.navigator.target_yaw
    target = where + np.array([0.3, 0.0, 0.0])
    ned = enu_to_ned(target)

    def stream(r: Rig) -> None:
        r.send(r.gcs.set_position_target_local_ned_encode(0, 1, 1, LOCAL, POSITION_ONLY, *ned, 0, 0, 0, 0, 0, 0,
                                                          NAN, 0))

    rig.hooks.append(stream)
    rig.run(0.2)
    assert rig.acks(rig.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0), M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_ACCEPTED]
    rig.run(5.0)
    assert np.linalg.norm(rig.true_pos - target) < 0.05
    assert rig.stack.navigator.target_yaw == yaw


# ----- 3: absurd external poses -----

def _external_positioning(rig: Rig, offset: list) -> None:
    """POS_SOURCE = 1; VISION_POSITION_ESTIMATE at 50 Hz from the true pose plus offset[0] (m, NED)."""
    rig.set_param("POS_SOURCE", 1)

    def vision(r: Rig) -> None:
        if r.vehicle.vehicle.time_ns % 20_000_000 == 0:
            r.send(r.gcs.vision_position_estimate_encode(int(r.t * 1e6), *(enu_to_ned(r.true_pos) + offset[0]),
                                                          *euler_enu_to_ned(*r.true_rpy)))

    rig.hooks.append(vision)


def _hostile_burst(rig: Rig, offset_ned) -> float:
    """A hostile client's 25 poses in 0.5 s, `offset_ned` (m) off the truth, between the service's poses.
    Returns the largest error of the position estimate meanwhile (m)."""
    worst = 0.0
    for _ in range(50):
        if rig.vehicle.vehicle.time_ns % 20_000_000 == 10_000_000:
            ned = enu_to_ned(rig.true_pos) + offset_ned
            rig.send(rig.gcs.vision_position_estimate_encode(int(rig.t * 1e6), *ned, *euler_enu_to_ned(*rig.true_rpy)))
        rig.step()
        worst = max(worst, float(np.linalg.norm(rig.stack.estimate.position - rig.true_pos)))
    return worst


def test_poses_1e12_m_or_100_m_off_are_refused_and_a_1_m_outlier_burst_is_gated(rig):
    """On external positioning, hovering: bursts of 25 poses in 0.5 s at 1e12 m and 100 m off, between the
    good ones, are refused before the estimator (outside the room, a STATUSTEXT); 25 poses 1 m off, inside
    the room, are rejected by the innovation gate (EKF2_EV_GATE, 5 sigma): the estimate stays within 5 cm of
    the truth throughout, GLOBAL_POSITION_INT goes on, the vehicle hovers within 10 cm."""
    _external_positioning(rig, [np.zeros(3)])
    where = hover(rig)
    estimator = rig.stack.estimator
    for bad in ([1e12, 1e12, 1e12], [100.0, 0.0, 0.0]):
        since = rig.t
        _hostile_burst(rig, np.array(bad))
        assert refused(rig, since, "external pose refused"), rig.texts()
        assert estimator.rejected_poses == 0
        rig.run(0.6)  # one refusal notice a second
    assert _hostile_burst(rig, np.array([1.0, 0.0, 0.0])) < 0.05
    assert estimator.rejected_poses == 25
    assert not refused(rig, 0.0, "positioning lost")
    still_hovering(rig, where)


def test_a_lasting_pose_offset_resets_the_estimate_to_the_poses_after_a_second(rig):
    """Poses that stay 0.5 m off (the positioning system re-referenced) are gated for GATE_RESET_S (1 s),
    then the position filter resets to them: the estimate follows the poses within 5 cm 2 s later."""
    offset = [np.zeros(3)]
    _external_positioning(rig, offset)
    hover(rig)
    offset[0] = np.array([0.5, 0.0, 0.0])  # north: K_E +y
    rig.run(3.0)
    assert 45 <= rig.stack.estimator.rejected_poses <= 60
    assert rig.stack.estimate.position[1] - rig.true_pos[1] == pytest.approx(0.5, abs=0.05)


# ----- 4: disarm with NaN parameters -----

def test_disarm_with_param2_nan_disarms_and_is_acknowledged(rig):
    """MAVSDK's disarm: param1 = 0, param2 = NaN. On the floor, armed: ACCEPTED, and disarmed."""
    rig.run(3.0)
    assert rig.acks(rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), M.MAV_CMD_COMPONENT_ARM_DISARM) == [
        M.MAV_RESULT_ACCEPTED]
    reply = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, NAN, NAN, NAN, NAN, NAN, NAN)
    assert rig.acks(reply, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_ACCEPTED]
    assert not rig.stack.armed


# ----- 5: NaN and inf in command parameters -----

@pytest.mark.parametrize("command, params", [
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (NAN, 1000)), (M.MAV_CMD_SET_MESSAGE_INTERVAL, (INF, 1000)),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ATTITUDE, NAN)),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ATTITUDE, INF)),
    (M.MAV_CMD_DO_SET_MODE, (1, NAN, 3)), (M.MAV_CMD_DO_SET_MODE, (1, 4, INF)),
    (M.MAV_CMD_DO_SET_MISSION_CURRENT, (NAN,)), (M.MAV_CMD_DO_SET_MISSION_CURRENT, (-INF,)),
    (M.MAV_CMD_REQUEST_MESSAGE, (NAN,)), (M.MAV_CMD_REQUEST_MESSAGE, (INF,)),
    (M.MAV_CMD_MISSION_START, (INF,)), (M.MAV_CMD_MISSION_START, (2.5,)),
    (M.MAV_CMD_DO_CHANGE_SPEED, (1, 1e-30)), (M.MAV_CMD_DO_CHANGE_SPEED, (1, INF)),
    (M.MAV_CMD_COMPONENT_ARM_DISARM, (NAN,)),
])
def test_bad_command_parameters_are_denied_with_a_reason(rig, command, params):
    """Each is answered with exactly one COMMAND_ACK, DENIED, and a STATUSTEXT; nothing raises."""
    rig.run(1.0)
    since = rig.t
    spacing = rig.stack.params["NAV_WP_SPACING"]
    reply = rig.command(command, *params)
    assert rig.acks(reply, command) == [M.MAV_RESULT_DENIED]
    assert refused(rig, since, "denied")
    assert rig.stack.params["NAV_WP_SPACING"] == spacing


# ----- 6: parameter names -----

def test_param_set_with_a_non_ascii_name_gets_param_error(rig):
    """PARAM_SET whose name is bytes 0xC3 0xA9 ... (not ASCII): PARAM_ERROR DOES_NOT_EXIST, name with '?'."""
    rig.run(0.5)
    raw = "MDL_MASSé".encode("utf-8")
    msg = rig.gcs.param_set_encode(1, 1, raw, 2.0, M.MAV_PARAM_TYPE_REAL32)
    errors = [m for m in rig.send(msg) if m.get_type() == "PARAM_ERROR"]
    assert len(errors) == 1 and errors[0].error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert rig.stack.params["MDL_MASS"] == 1.4


# ----- 7: missions, take-offs and setpoints outside -----

@pytest.mark.parametrize("item, result", [
    ((REL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 0, 0, NAN), M.MAV_MISSION_INVALID_PARAM7),
    ((REL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 0, 0, INF), M.MAV_MISSION_INVALID_PARAM7),
    ((REL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 910_000_000, 190_596_000, 1.5), M.MAV_MISSION_INVALID_PARAM5_X),
    ((REL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 474_725_000, 1_900_000_000, 1.5), M.MAV_MISSION_INVALID_PARAM6_Y),
    ((LOCAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 0, 0, -1e30), M.MAV_MISSION_DENIED),
    ((LOCAL, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, 0, 0, 0.5), M.MAV_MISSION_DENIED),  # below the floor
    ((REL, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, 0, 0, 100.0), M.MAV_MISSION_DENIED),
    ((LOCAL, M.MAV_CMD_DO_CHANGE_SPEED, 1, 1e-30, -1, 0, 0, 0, 0), M.MAV_MISSION_INVALID_PARAM2),
])
def test_impossible_mission_items_are_refused_at_upload(rig, item, result):
    """NaN/inf heights, latitude 91 deg, longitude 190 deg, z = -1e30, a waypoint 0.5 m below the floor, a
    100 m take-off, a speed of 1e-30 m/s: the MISSION_ACK the spec names, a STATUSTEXT, no mission stored."""
    rig.run(1.0)
    since = rig.t
    assert upload_mission(rig, [item]) == result
    assert refused(rig, since, "mission refused")
    assert rig.commander.mission == []


@pytest.mark.parametrize("height", [INF, -INF, 100.0])
def test_take_offs_of_inf_or_100_m_are_denied(rig, height):
    """NAV_TAKEOFF with param7 = +-inf (no longer the default height) or 100 m relative: DENIED, not armed."""
    rig.run(3.0)
    since = rig.t
    reply = rig.command_int(M.MAV_CMD_NAV_TAKEOFF, REL, z=height)
    assert rig.acks(reply, M.MAV_CMD_NAV_TAKEOFF) == [M.MAV_RESULT_DENIED]
    assert refused(rig, since, "take-off denied")
    assert not rig.stack.armed


@pytest.mark.parametrize("east, north, up", [(13.0, 0.0, 1.0), (0.0, -16.0, 1.0), (0.0, 0.0, 21.0), (0.0, 0.0, -1.0)])
def test_offboard_targets_outside_the_room_or_below_the_floor_are_refused(rig, east, north, up):
    """Offboard position setpoints 10-16 m outside the room, 21 m up, or 1 m below the floor: refused with a
    STATUSTEXT; OFFBOARD is DENIED and the vehicle hovers where it was."""
    where = hover(rig)
    since = rig.t
    ned = enu_to_ned(np.array([east, north, up]))

    def stream(r: Rig) -> None:
        r.send(r.gcs.set_position_target_local_ned_encode(0, 1, 1, LOCAL, POSITION_ONLY, *ned, 0, 0, 0, 0, 0, 0,
                                                          0, 0))

    rig.hooks.append(stream)
    rig.run(0.3)
    assert rig.acks(rig.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0), M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_DENIED]
    assert refused(rig, since, "offboard setpoint refused: position")
    still_hovering(rig, where)


# ----- 8: model parameters in flight, landed detection -----

def test_model_parameters_are_refused_while_armed_on_the_floor_and_in_the_air(rig):
    """MDL_MASS = 2.39 kg (in range) while armed on the floor, and again in the air: PARAM_ERROR
    PERMISSION_DENIED, the value stays 1.4 kg, the vehicle hovers. Tuning gains may still change."""
    rig.run(3.0)
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    for stage in ("floor", "air"):
        if stage == "air":
            where = hover(rig)
        msg = rig.gcs.param_set_encode(1, 1, b"MDL_MASS", 2.39, M.MAV_PARAM_TYPE_REAL32)
        errors = [m for m in rig.send(msg) if m.get_type() == "PARAM_ERROR"]
        assert [e.error for e in errors] == [M.MAV_PARAM_ERROR_PERMISSION_DENIED], stage
        assert rig.stack.params["MDL_MASS"] == 1.4
    rig.set_param("BS_POS_A1", 0.8)
    still_hovering(rig, where)


def test_the_registry_refuses_model_parameters_while_armed():
    registry = ParamRegistry()
    registry.armed = True
    with pytest.raises(ParamError, match="armed"):
        registry.set("MDL_MASS", 2.39)
    registry.armed = False
    assert registry.set("MDL_MASS", 2.39) == 2.39


def test_a_vehicle_killed_in_the_air_is_in_the_air_and_cannot_be_armed_there(rig):
    """A forced disarm (param2 = 21196) at 1 m: the vehicle falls; while its estimate is above 0.3 m,
    EXTENDED_SYS_STATE says IN_AIR (not ON_GROUND) and ARM is DENIED ("in the air"), so no home is taken in
    mid-air; on the floor it may arm again."""
    hover(rig)
    kill = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    assert rig.acks(kill, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_ACCEPTED]
    assert rig.commander.landed_state.name == "IN_AIR"
    since = rig.t
    reply = rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert rig.acks(reply, M.MAV_CMD_COMPONENT_ARM_DISARM) == [M.MAV_RESULT_DENIED]
    assert refused(rig, since, "in the air")
    rig.run(3.0)
    assert rig.commander.landed_state.name == "ON_GROUND"
    assert rig.of("EXTENDED_SYS_STATE")[-1][1].landed_state == M.MAV_LANDED_STATE_ON_GROUND
