"""Every message the vehicle handles, with NaN, inf, -inf, huge and tiny values in every field (floats) and
the extremes of every integer field, fed to a hovering vehicle on external positioning (in process,
tests/flightstack/vehicle_rig.py): every command is answered with one COMMAND_ACK, no handler raises
(VehicleEndpoint.handler_errors stays 0), and the vehicle is still flying inside the room afterwards."""

import math

import numpy as np
from pymavlink.dialects.v20 import common as M
from vehicle_rig import Rig

from flightstack.geofence import Geofence
from flightstack.mavlink.params_protocol import encode_int
from frames.ned import enu_to_ned, euler_enu_to_ned

BAD_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 1e-30, -1e-30)
INT_EXTREMES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
                "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint64_t": (0, 2**64 - 1),
                "int64_t": (-(2**63), 2**63 - 1)}
HOLD = (1, 4, 3)  # DO_SET_MODE: custom, AUTO, LOITER
#: The commands the vehicle handles, each with parameters it accepts (one at a time is made bad).
COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: (1, 0, 0, 0, 0, 0, 0),
    M.MAV_CMD_NAV_TAKEOFF: (0, 0, 0, math.nan, math.nan, math.nan, math.nan),
    M.MAV_CMD_NAV_LAND: (0, 0, 0, math.nan, math.nan, math.nan, math.nan),
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: (0, 0, 0, 0, 0, 0, 0),
    M.MAV_CMD_DO_SET_MODE: HOLD + (0, 0, 0, 0),
    M.MAV_CMD_MISSION_START: (0, 0, 0, 0, 0, 0, 0),
    M.MAV_CMD_DO_SET_MISSION_CURRENT: (0, 0, 0, 0, 0, 0, 0),
    M.MAV_CMD_DO_REPOSITION: (-1, 0, 0, math.nan, math.nan, math.nan, math.nan),
    M.MAV_CMD_DO_CHANGE_SPEED: (1, 0.4, -1, 0, 0, 0, 0),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: (M.MAVLINK_MSG_ID_VFR_HUD, 250_000, 0, 0, 0, 0, 0),
    M.MAV_CMD_REQUEST_MESSAGE: (M.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0),
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: (1, 0, 0, 0, 0, 0, 0),
    M.MAV_CMD_GET_HOME_POSITION: (0, 0, 0, 0, 0, 0, 0),
    M.MAV_CMD_DO_SET_HOME: (0, 0, 0, 0, 0, 0, 0),  # not handled: answered UNSUPPORTED
}


def variants(msg_class, base: dict, skip=()):
    """Field dicts: `base` with one field at a time set to each bad value of its type (arrays: all elements,
    then the first only); char fields get a non-ASCII name and an empty one."""
    lengths = dict(zip(msg_class.ordered_fieldnames, msg_class.array_lengths))  # in wire order
    for name, kind in zip(msg_class.fieldnames, msg_class.fieldtypes):
        length = lengths[name]
        if name in skip:
            continue
        if kind == "char":
            values = [b"\xc3\xa9\xff", b""]
        elif kind in ("float", "double"):
            values = list(BAD_FLOATS)
        else:
            values = list(INT_EXTREMES[kind])
        for value in values:
            if length and kind != "char":
                yield {**base, name: [value] * length}
                yield {**base, name: [value] + list(base[name][1:])}
            else:
                yield {**base, name: value}


def encode(msg_class, fields: dict):
    return msg_class(*(fields[name] for name in msg_class.fieldnames))


def hover_on_external_poses(rig: Rig) -> None:
    rig.set_param("POS_SOURCE", 1)

    def vision(r: Rig) -> None:
        if r.vehicle.vehicle.time_ns % 20_000_000 == 0:
            r.send(r.gcs.vision_position_estimate_encode(int(r.t * 1e6), *enu_to_ned(r.true_pos),
                                                          *euler_enu_to_ned(*r.true_rpy)))

    rig.hooks.append(vision)
    rig.run(3.0)
    assert rig.acks(rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan),
                    M.MAV_CMD_NAV_TAKEOFF) == [M.MAV_RESULT_ACCEPTED]
    rig.run_until(lambda: rig.commander.mode.value == "HOLD", 15, "take-off done")
    rig.run(1.0)


def test_every_message_with_bad_values_in_every_field(tmp_path):
    rig = Rig(tmp_path)
    try:
        hover_on_external_poses(rig)
        endpoint = rig.vehicle.endpoint
        fence = Geofence.from_params(rig.stack.params)
        sent = unanswered = 0

        def feed(msg) -> list:
            nonlocal sent
            sent += 1
            rig.vehicle.endpoint.receive(msg.pack(rig.gcs), ("127.0.0.1", 9))
            return rig.drain()

        def restore() -> None:
            """HOLD after each message (a fuzzed LAND or RTL is a valid command), then one control period."""
            reply = rig.command(M.MAV_CMD_DO_SET_MODE, *HOLD)
            assert rig.acks(reply, M.MAV_CMD_DO_SET_MODE) == [M.MAV_RESULT_ACCEPTED]
            rig.step()
            assert rig.stack.armed and fence.violation(rig.stack.estimate.position) is None, rig.texts()[-5:]

        for command, params in COMMANDS.items():
            base = dict(target_system=1, target_component=1, command=command, confirmation=0,
                        **{f"param{k + 1}": v for k, v in enumerate(params)})
            for fields in variants(M.MAVLink_command_long_message, base, skip=("target_system", "target_component",
                                                                                 "command")):
                reply = feed(encode(M.MAVLink_command_long_message, fields))
                unanswered += len(rig.acks(reply, command)) != 1
                restore()
            base = dict(target_system=1, target_component=1, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                        command=command, current=0, autocontinue=0, x=0, y=0, z=params[6],
                        **{f"param{k + 1}": v for k, v in enumerate(params[:4])})
            for fields in variants(M.MAVLink_command_int_message, base, skip=("target_system", "target_component",
                                                                                "command")):
                reply = feed(encode(M.MAVLink_command_int_message, fields))
                unanswered += len(rig.acks(reply, command)) != 1
                restore()
        assert unanswered == 0

        here = enu_to_ned(rig.stack.prefilter.state[0, :3])
        streams = [
            (M.MAVLink_set_position_target_local_ned_message,
             dict(time_boot_ms=0, target_system=1, target_component=1, coordinate_frame=M.MAV_FRAME_LOCAL_NED,
                  type_mask=0, x=here[0], y=here[1], z=here[2], vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0,
                  yaw=0.0, yaw_rate=0.0)),
            (M.MAVLink_vision_position_estimate_message,
             dict(usec=0, x=here[0], y=here[1], z=here[2], roll=0.0, pitch=0.0, yaw=0.0, covariance=[0.01] * 21,
                  reset_counter=0)),
            (M.MAVLink_att_pos_mocap_message,
             dict(time_usec=0, q=[1.0, 0.0, 0.0, 0.0], x=here[0], y=here[1], z=here[2], covariance=[0.01] * 21)),
            (M.MAVLink_param_set_message,
             dict(target_system=1, target_component=1, param_id=b"BS_POS_A1", param_value=0.7,
                  param_type=M.MAV_PARAM_TYPE_REAL32)),
            (M.MAVLink_param_set_message,
             dict(target_system=1, target_component=1, param_id=b"POS_SOURCE", param_value=encode_int(1),
                  param_type=M.MAV_PARAM_TYPE_INT32)),
            (M.MAVLink_param_request_read_message,
             dict(target_system=1, target_component=1, param_id=b"MDL_MASS", param_index=-1)),
            (M.MAVLink_request_data_stream_message,
             dict(target_system=1, target_component=1, req_stream_id=M.MAV_DATA_STREAM_EXTRA2, req_message_rate=4,
                  start_stop=1)),
            (M.MAVLink_heartbeat_message,
             dict(type=M.MAV_TYPE_GCS, autopilot=M.MAV_AUTOPILOT_INVALID, base_mode=0, custom_mode=0,
                  system_status=M.MAV_STATE_ACTIVE, mavlink_version=3)),
            (M.MAVLink_ping_message, dict(time_usec=0, seq=0, target_system=0, target_component=0)),
            (M.MAVLink_timesync_message, dict(tc1=0, ts1=0, target_system=0, target_component=0)),
            (M.MAVLink_mission_set_current_message, dict(target_system=1, target_component=1, seq=0)),
            (M.MAVLink_log_request_list_message, dict(target_system=1, target_component=1, start=0, end=0xFFFF)),
            (M.MAVLink_log_request_data_message, dict(target_system=1, target_component=1, id=1, ofs=0, count=90)),
        ]
        for msg_class, base in streams:
            for fields in variants(msg_class, base, skip=("target_system", "target_component")):
                feed(encode(msg_class, fields))
                restore()
        restore()

        for frame, command, z in ((M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, here[2]),
                                  (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF, 1.0),
                                  (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_LAND, 0.0),
                                  (M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0.0)):
            base = dict(target_system=1, target_component=1, seq=0, frame=frame, command=command, current=1,
                        autocontinue=1, param1=0.0, param2=0.5, param3=0.0, param4=math.nan, x=0, y=0, z=z,
                        mission_type=M.MAV_MISSION_TYPE_MISSION)
            for fields in variants(M.MAVLink_mission_item_int_message, base,
                                   skip=("target_system", "target_component", "seq", "mission_type")):
                requests = feed(rig.gcs.mission_count_encode(1, 1, 1, M.MAV_MISSION_TYPE_MISSION))
                assert [m.seq for m in requests if m.get_type() == "MISSION_REQUEST_INT"] == [0]
                acks = [m for m in feed(encode(M.MAVLink_mission_item_int_message, fields))
                        if m.get_type() == "MISSION_ACK"]
                assert len(acks) == 1, fields
                restore()

        assert endpoint.handler_errors == 0
        assert sent > 1500
        rig.run(3.0)
        assert rig.stack.armed and rig.commander.landed_state.name == "IN_AIR"
        assert fence.violation(rig.true_pos) is None and rig.true_pos[2] > 0.5
        assert np.linalg.norm(rig.stack.estimate.position - rig.true_pos) < 0.05
        assert rig.of("GLOBAL_POSITION_INT", rig.t - 1.0)
    finally:
        rig.close()
