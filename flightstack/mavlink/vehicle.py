"""The vehicle's MAVLink 2 endpoint: one system id, component 1 (the autopilot), common dialect.

It is pure of sockets: `receive(bytes, address)` takes datagrams, `tick(now_ns)` runs once per control
period on simulation time, and `outbox` collects the datagrams to send as (address, bytes). Every address
is a link of its own (flightstack/mavlink/links.py: its rates, budget and queues): an answer goes to the
link that asked, what is meant for all (HEARTBEAT, STATUSTEXT, parameter changes, mission progress) to every
link. The UDP socket lives in `flightstack.mavlink.udp`. Identity: a PX4-style quadrotor (see
flightstack/mavlink/modes.py and the README's MAVLink section for why), bytewise parameter encoding,
MISSION_INT, COMMAND_INT.

All frame conversions between K_E (ENU, FLU bodies) and MAVLink's NED / FRD happen through frames.ned.
MAVLink's local frame (LOCAL_POSITION_NED, SET_POSITION_TARGET_LOCAL_NED, VISION_POSITION_ESTIMATE,
ATT_POS_MOCAP, MISSION_ITEM_INT in LOCAL_NED) shares K_E's origin: the room's floor centre.
"""

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flightstack import geofence
from flightstack.commander import (
    MAX_CRUISE_SPEED,
    SPEED_PER_SPACING,
    Commander,
    LandedState,
    Mode,
    Verdict,
    min_cruise_speed,
)
from flightstack.mavlink import modes
from flightstack.mavlink.datagrams import parse_datagram
from flightstack.mavlink.links import Link, Links
from flightstack.mavlink.log_protocol import LogProtocol
from flightstack.mavlink.mission_protocol import MissionProtocol, StoredItem
from flightstack.mavlink.numbers import INT16, INT32, UINT16, clamped, whole, wrapped
from flightstack.mavlink.params_protocol import ParamProtocol
from flightstack.mavlink.rejects import RejectCounters
from flightstack.mavlink.signing import VehicleSigning
from flightstack.mission import ItemKind, MissionItem
from frames.ned import (
    GeoOrigin,
    enu_to_ned,
    euler_enu_to_ned,
    euler_ned_to_enu,
    flu_to_frd,
    ned_to_enu,
    pose_covariance_enu_to_ned,
    quat_enu_to_ned,
)
from frames.rotations import euler_from_quat, quat_from_euler

NS = 1_000_000_000
M = mavlink
log = logging.getLogger(__name__)

CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
SOFTWARE_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0, release (PX4's encoding)

#: Default telemetry, message id -> rate (Hz); SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM change them.
DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.2,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 10.0,
    M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 2.0,
    M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 2.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 10.0,  # THR_MEAS, see _measured_thrust
}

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

FORCE_MAGIC = 21196  # ARM_DISARM param2 that forces (PX4, MAVSDK's kill)
#: SYS_STATUS's present sensors. The positioning system's attitude is the heading source, reported as the
#: magnetometer (MAVSDK's health_all_ok needs a healthy one, as PX4 reports); the room is the geofence.
SENSOR_BITS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
               | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
               | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_GEOFENCE | M.MAV_SYS_STATUS_PREARM_CHECK)
FTP_NAK, FTP_ERR_UNKNOWN_COMMAND = 129, 9
MAX_INTERVAL_US = 3.6e9  # SET_MESSAGE_INTERVAL: an hour at most
MESSAGE_ID_MAX = 2**24 - 1  # MAVLink 2 message ids are 24 bits
MISSION_SEQ_MAX = 2**16 - 1


@dataclass
class ExternalPose:
    """A pose from VISION_POSITION_ESTIMATE or ATT_POS_MOCAP, converted to K_E."""

    time_ns: int
    position: np.ndarray  # m, ENU
    attitude: np.ndarray  # roll, pitch, yaw (rad), FLU in ENU
    variance: np.ndarray | None = None  # (6,) of x, y, z (m^2, ENU), roll, pitch, yaw (rad^2); None: not sent


def pose_variance_from_mavlink(covariance) -> np.ndarray | None:
    """The (6,) variances in K_E (x, y, z m^2; roll, pitch, yaw rad^2) of a pose message's covariance (the
    upper triangle, row-major, of the 6 x 6 of NED x, y, z and FRD roll, pitch, yaw); None when its first
    element is NaN (MAVLink: unknown), any is not finite, or a variance is not positive."""
    upper = np.asarray(covariance, dtype=float)
    if len(upper) != 21 or not np.isfinite(upper).all():
        return None
    full = np.zeros((6, 6))
    full[np.triu_indices(6)] = upper
    full = full + np.triu(full, 1).T
    variance = np.diag(pose_covariance_enu_to_ned(full)).copy()  # the map is its own inverse
    return variance if (variance > 0).all() else None


class VehicleEndpoint:
    def __init__(self, system_id: int, commander: Commander, origin: GeoOrigin = GeoOrigin(),
                 on_param_change: Callable[[str, float], None] = lambda name, value: None):
        self.system_id = system_id
        self.commander = commander
        self.stack = commander.stack
        self.origin = origin
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.outbox: list[tuple[object, bytes]] = []  # (address, datagram)
        self.links = Links(system_id, M.MAV_COMP_ID_AUTOPILOT1,
                           {mid: int(NS / hz) for mid, hz in DEFAULT_RATES_HZ.items()},
                           pack=lambda msg, mav: self.signing.pack(msg, mav))  # signed when signing is on
        self._asker: tuple[Link, int, int] | None = None  # (link, system, component) of the message being handled
        self._replies: list | None = None  # the messages sent in answer to the message being handled
        self.external_pose: ExternalPose | None = None
        self.now_ns = 0
        self.received = 0
        self._statustext_id = 0  # last id of a chunked STATUSTEXT
        self.handler_errors = 0  # messages whose handling raised (logged)
        self.rejects = RejectCounters()
        self.signing = VehicleSigning(system_id, self.statustext)  # off until SETUP_SIGNING or a key file
        self.params = ParamProtocol(self.stack.params, self.mav, self._send, self.statustext,
                                    lambda: self.commander.landed_state is not LandedState.ON_GROUND, on_param_change,
                                    self._bulk_to_asker)
        self.missions = MissionProtocol(self.mav, self._send, self._on_mission_changed, self._on_set_current)
        self.missions.accepts = self._mission_item_result
        self.log_dir: Path | None = None  # whose *.mcap files LOG_REQUEST_LIST lists; set by the SITL's owner
        self.logs = LogProtocol(self.mav, self._send, lambda: self.log_dir,
                                lambda: "armed, a flight log is being written" if self.stack.armed else None,
                                self.statustext, self._bulk_to_asker)
        self._builders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._gps_global_origin,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            M.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            M.MAVLINK_MSG_ID_HIGHRES_IMU: self._highres_imu,
            M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self._estimator_status,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self._actuator_output_status,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self._mission_current,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target,
            M.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
            M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self._measured_thrust,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }

    # ----- wire -----
    def add_link(self, address) -> Link:
        """A configured ground address (`--gcs`): a link from the start, telemetry flowing before it speaks."""
        return self.links.get(address, self.now_ns, configured=True)

    def _send(self, msg, target_system: int | None = None, target_component: int | None = None) -> None:
        """Queue `msg` on its links. No target: the link that asked (while a message is handled), else all;
        target 0: all; a target: the link it was last heard on (the asker's own when it is the asker)."""
        if self._replies is not None:  # answering a message: the refusals among the replies are counted
            self._replies.append(msg)
        for link in self._destinations(target_system, target_component):
            link.queue(msg)

    def _destinations(self, target_system: int | None, target_component: int | None) -> list[Link]:
        asker = self._asker
        if target_system is None:
            return [asker[0]] if asker is not None else list(self.links)
        if target_system == 0:
            return list(self.links)
        if asker is not None and asker[1] == target_system and target_component in (0, asker[2]):
            return [asker[0]]
        link = self.links.route(target_system, target_component or 0)
        return [link] if link is not None else list(self.links)

    def _bulk_to_asker(self, key, source) -> None:
        """Start a paced transfer (source() gives its next message, None at the end) on the asking link."""
        links = [self._asker[0]] if self._asker is not None else list(self.links)
        for link in links:
            link.add_bulk(key, source)

    def receive(self, data: bytes, address=None) -> None:
        """One datagram from `address`; every message in it is handled, and the answers go out at once."""
        link = self.links.get(address, self.now_ns) if address is not None else None
        for msg in parse_datagram(self.mav, data):
            self.received += 1
            if not self.rejects.admit(msg, self.system_id, M.MAV_COMP_ID_AUTOPILOT1):
                continue
            if not self.signing.admit(msg, address):
                continue
            if link is not None:
                self.links.heard(link, msg.get_srcSystem(), msg.get_srcComponent(), self.now_ns)
                self._asker = (link, msg.get_srcSystem(), msg.get_srcComponent())
            self._replies = []
            try:
                self._handle(msg)
            except Exception:  # one bad message must not take the autopilot (and every vehicle) down
                self.handler_errors += 1
                self.rejects.handler_errors += 1
                log.exception("vehicle %d: handling %s failed", self.system_id, msg.get_type())
            finally:
                self._asker = None
            self.rejects.judge_replies(self._replies)
            self._replies = None
        summary = self.rejects.summary(self.now_ns)
        if summary is not None:
            self.statustext(M.MAV_SEVERITY_NOTICE, summary)
        for each in self.links:
            self.outbox += [(each.address, datagram) for datagram in each.flush()]

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT to every link, split into 50-character chunks with a shared id when longer (MAVLink 2)."""
        raw = text.encode("ascii", errors="replace")
        chunks = [raw[i:i + 50] for i in range(0, max(len(raw), 1), 50)]
        ident = 0
        if len(chunks) > 1:
            self._statustext_id = self._statustext_id % 65535 + 1
            ident = self._statustext_id
        for k, chunk in enumerate(chunks):
            self._send(self.mav.statustext_encode(severity, chunk, ident, k), 0, 0)

    # ----- per control period -----
    def tick(self, now_ns: int) -> None:
        self.now_ns = now_ns
        c = self.commander
        for notice in c.notices:
            self.statustext(notice.severity, notice.text)
        c.notices.clear()
        for seq in c.reached:
            if seq < len(self.missions.items):  # the mission may have been replaced or cleared meanwhile
                self.missions.item_reached(seq)
                self.missions.set_current(min(seq + 1, len(self.missions.items) - 1))
                self._send(self._mission_current())
        c.reached.clear()
        self.missions.tick(now_ns)
        built: dict = {}  # one message per stream and period, shared by the links it is due on

        def telemetry(mid: int):
            if mid not in built:
                built[mid] = self._builders[mid]()
            return built[mid]

        for link in self.links:
            self.outbox += [(link.address, datagram) for datagram in link.tick(now_ns, telemetry)]

    # ----- incoming -----
    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        if self.params.handle(msg) or self.missions.handle(msg, self.now_ns) or self.logs.handle(msg):
            return
        handler = getattr(self, "_on_" + kind.lower(), None)
        if handler is not None:
            handler(msg)

    def _for_us(self, msg) -> bool:
        return msg.target_system in (0, self.system_id) and msg.target_component in (0, M.MAV_COMP_ID_AUTOPILOT1)

    def _on_heartbeat(self, msg) -> None:
        if msg.type == M.MAV_TYPE_GCS and self.signing.trusted(msg):
            self.commander.gcs_heartbeat(self.now_ns)

    def _on_ping(self, msg) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            self._send(self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_timesync(self, msg) -> None:
        if msg.tc1 == 0:
            self._send(self.mav.timesync_encode(self.now_ns, msg.ts1))

    def _on_file_transfer_protocol(self, msg) -> None:
        """No MAVLink FTP here: NAK every request, so MAVProxy falls back to PARAM_REQUEST_LIST at once."""
        if msg.target_system not in (0, self.system_id):
            return
        request = bytes(msg.payload)
        reply = bytearray(251)
        reply[0:3] = request[0:3]  # seq, session
        reply[3] = FTP_NAK
        reply[4] = 1  # size of data
        reply[5] = request[3]  # the refused opcode
        reply[12] = FTP_ERR_UNKNOWN_COMMAND
        self._send(self.mav.file_transfer_protocol_encode(0, msg.get_srcSystem(), msg.get_srcComponent(), reply))

    def _on_request_data_stream(self, msg) -> None:
        """The asking link's legacy stream groups (MAVProxy asks every 15 s): other links keep their rates."""
        if not self._for_us(msg) or self._asker is None:
            return
        groups = STREAM_GROUPS.values() if msg.req_stream_id == M.MAV_DATA_STREAM_ALL else [
            STREAM_GROUPS.get(msg.req_stream_id, ())]
        rate = msg.req_message_rate if msg.start_stop else 0
        for group in groups:
            for mid in group:
                self._asker[0].set_interval(mid, int(NS / rate) if rate > 0 else 0)

    def _on_set_position_target_local_ned(self, msg) -> None:
        if not self._for_us(msg):
            return
        mask = msg.type_mask
        ignore_pos = mask & 0b111 == 0b111
        ignore_vel = mask & 0b111000 == 0b111000
        ignore_yaw = bool(mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        position = velocity = None
        if msg.coordinate_frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED):
            self.statustext(4, f"offboard: frame {msg.coordinate_frame} unsupported (LOCAL_NED only)")
            return
        if not ignore_pos:
            position = ned_to_enu([msg.x, msg.y, msg.z])
            if msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
                position = ned_to_enu([msg.x, msg.y, msg.z]) + self.stack.prefilter.state[0, :3]
        if not ignore_vel:
            velocity = ned_to_enu([msg.vx, msg.vy, msg.vz])
        yaw = None  # NaN: keep the yaw
        if not ignore_yaw and not math.isnan(msg.yaw):
            if not abs(msg.yaw) <= 2 * math.pi:
                self.commander.refusal_notice("offboard", f"offboard setpoint refused: yaw {msg.yaw} rad")
                return
            yaw = euler_ned_to_enu(0.0, 0.0, msg.yaw)[2]
        self.commander.offboard_setpoint(position, velocity, yaw)  # a refusal is the commander's notice

    def _on_vision_position_estimate(self, msg) -> None:
        roll, pitch, yaw = euler_ned_to_enu(msg.roll, msg.pitch, msg.yaw)
        self._external(ned_to_enu([msg.x, msg.y, msg.z]), (roll, pitch, yaw), msg.covariance)

    def _on_att_pos_mocap(self, msg) -> None:
        q = np.array(msg.q, dtype=float)
        norm = float(np.linalg.norm(q))
        if not abs(norm - 1.0) < 0.1:  # NaN too
            self.commander.refusal_notice("pose", f"external pose refused: quaternion of norm {norm:.3g}")
            return
        roll, pitch, yaw = euler_ned_to_enu(*euler_from_quat(q / norm))
        self._external(ned_to_enu([msg.x, msg.y, msg.z]), (roll, pitch, yaw), msg.covariance)

    def _external(self, position, attitude, covariance) -> None:
        """A pose for the estimator, unless it is not finite or outside the room (with EXTERNAL_POSE_SLACK):
        no positioning system indoors can see there. Outliers inside the room are the estimator's gate's."""
        position, attitude = np.asarray(position, float), np.asarray(attitude, float)
        why = geofence.outside_room(position, geofence.EXTERNAL_POSE_SLACK)
        if why is None and not (np.abs(attitude) <= 2 * math.pi).all():  # NaN too
            why = f"attitude {attitude} rad"
        if why:
            self.commander.refusal_notice("pose", f"external pose refused: {why}")
            return
        self.external_pose = ExternalPose(self.now_ns, position, attitude, pose_variance_from_mavlink(covariance))

    # ----- commands -----
    def _on_command_long(self, msg) -> None:
        if self._for_us(msg):
            self._command(msg, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7),
                          M.MAV_FRAME_GLOBAL)

    def _on_command_int(self, msg) -> None:
        if self._for_us(msg):
            x, y = msg.x, msg.y
            if msg.frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                x, y = x / 1e7, y / 1e7
            self._command(msg, (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z), msg.frame)

    def _ack(self, msg, result: int, text: str = "") -> None:
        self._send(self.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()),
                   msg.get_srcSystem(), msg.get_srcComponent())
        if text:
            self.statustext(4 if result != M.MAV_RESULT_ACCEPTED else 6, text)

    def _verdict(self, msg, verdict: Verdict, what: str) -> None:
        if verdict.accepted:
            self._ack(msg, M.MAV_RESULT_ACCEPTED)
        else:
            self._ack(msg, M.MAV_RESULT_DENIED, f"{what} denied: {verdict.reason}")

    def _denied(self, msg, text: str) -> None:
        self._ack(msg, M.MAV_RESULT_DENIED, f"command {msg.command} denied: {text}")

    def _command(self, msg, p, frame: int) -> None:
        """Every command is answered: parameters that are not what the command takes (NaN where a number is
        needed, inf, out of range, not whole) are DENIED with the reason."""
        cmd, c = msg.command, self.commander
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not 0 <= p[0] <= 1:
                self._denied(msg, f"param1 {p[0]} is neither 0 (disarm) nor 1 (arm)")
            elif p[0] >= 0.5:
                self._verdict(msg, c.arm(), "arming")
            else:
                self._verdict(msg, c.disarm(force=p[1] == FORCE_MAGIC), "disarming")
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            self._verdict(msg, c.takeoff(self._takeoff_height(p[6], frame)), "take-off")
        elif cmd == M.MAV_CMD_NAV_LAND:
            self._verdict(msg, c.land(), "landing")
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._verdict(msg, c.return_to_launch(), "return to launch")
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            main, sub = whole(p[1], 0, 255), 0 if math.isnan(p[2]) else whole(p[2], 0, 255)
            mode = None if main is None or sub is None else modes.mode_from_px4(main, sub)
            if main is None or sub is None:
                self._denied(msg, f"custom mode {p[1]}.{p[2]} is not two whole numbers in [0, 255]")
            elif mode is None:
                self._ack(msg, M.MAV_RESULT_UNSUPPORTED, f"mode {main}.{sub} unsupported: no manual input")
            else:
                self._verdict(msg, c.set_mode(mode), f"mode {mode.value}")
        elif cmd == M.MAV_CMD_MISSION_START:
            first = None if math.isnan(p[0]) or p[0] == 0 else whole(p[0], 0, MISSION_SEQ_MAX)
            if first is None and not (math.isnan(p[0]) or p[0] == 0):
                self._denied(msg, f"first item {p[0]} is not a mission sequence number")
            else:
                self._verdict(msg, c.start_mission(first), "mission start")
        elif cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = whole(p[0], 0, MISSION_SEQ_MAX)
            if seq is not None and self.missions.command_set_current(seq):
                self._ack(msg, M.MAV_RESULT_ACCEPTED)
            else:
                self._denied(msg, f"no mission item {p[0]}")
        elif cmd == M.MAV_CMD_DO_REPOSITION:
            self._reposition(msg, p, frame)
        elif cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            self._change_speed(msg, p[1])
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            message_id = whole(p[0], 0, MESSAGE_ID_MAX)
            if message_id is None:
                self._denied(msg, f"message id {p[0]} is not a whole number")
            else:
                self._set_interval(msg, message_id, p[1])
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            message_id = whole(p[0], 0, MESSAGE_ID_MAX)
            if message_id is None:
                self._denied(msg, f"message id {p[0]} is not a whole number")
            else:
                self._request_message(msg, message_id)
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(msg, M.MAV_RESULT_ACCEPTED)
            self._send(self._autopilot_version())
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            home = self._home_position()
            self._ack(msg, M.MAV_RESULT_ACCEPTED if home else M.MAV_RESULT_TEMPORARILY_REJECTED)
            if home:
                self._send(home)
        else:
            self._ack(msg, M.MAV_RESULT_UNSUPPORTED, f"command {cmd} unsupported")

    def _takeoff_height(self, altitude: float, frame: int) -> float | None:
        """NAV_TAKEOFF's param7 as a height above home: NaN takes MIS_TAKEOFF_ALT (MAVSDK sends NaN); a value
        below home's altitude is read as relative (MAVProxy sends `takeoff 1.5` as 1.5), else AMSL; an
        infinite one stays infinite, for the commander to refuse."""
        if math.isnan(altitude):
            return None
        home_alt = self.origin.alt_m + self._home_z()
        if frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) or altitude < home_alt:
            return altitude
        return altitude - home_alt

    def _reposition(self, msg, p, frame: int) -> None:
        here = self.stack.prefilter.state[0, :3]
        lat, lon, alt = p[4], p[5], p[6]
        target = here.copy()
        if not (abs(lat) <= 90 or math.isnan(lat)) or not (abs(lon) <= 180 or math.isnan(lon)):
            self._denied(msg, f"latitude {lat} or longitude {lon} out of range")
            return
        if math.isfinite(lat) and math.isfinite(lon) and (lat, lon) != (0, 0):
            target[:2] = self.origin.to_local(lat, lon, self.origin.alt_m)[:2]
        if math.isfinite(alt):
            rel = frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            home_z = self._home_z()
            target[2] = home_z + alt if rel else alt - self.origin.alt_m
        if math.isinf(alt) or not (math.isnan(p[3]) or abs(p[3]) <= 360):
            self._denied(msg, f"altitude {alt} m or yaw {p[3]} deg out of range")
            return
        yaw = None if math.isnan(p[3]) else euler_ned_to_enu(0.0, 0.0, math.radians(p[3]))[2]
        self._verdict(msg, self.commander.reposition(target, yaw), "reposition")

    def _change_speed(self, msg, speed: float) -> None:
        """DO_CHANGE_SPEED: the cruise speed comes from the waypoint spacing (flightstack.commander's
        SPEED_PER_SPACING), so NAV_WP_SPACING becomes speed / 0.86 1/s; outside [0.043, 0.7] m/s it is refused."""
        if math.isnan(speed) or (math.isfinite(speed) and speed <= 0):
            self._ack(msg, M.MAV_RESULT_ACCEPTED)  # -1 (or NaN): no change
            return
        slowest = min_cruise_speed(self.stack.params)
        if not slowest <= speed <= MAX_CRUISE_SPEED:
            self._ack(msg, M.MAV_RESULT_DENIED,
                      f"speed {speed:.3g} m/s denied: between {slowest:.3f} and {MAX_CRUISE_SPEED} m/s")
            return
        self.stack.params.set("NAV_WP_SPACING", speed / SPEED_PER_SPACING)
        self._ack(msg, M.MAV_RESULT_ACCEPTED)

    def _set_interval(self, msg, message_id: int, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL for the asking link only (0: its default, -1: off, at most one per 1 ms)."""
        if message_id not in self._builders or message_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._ack(msg, M.MAV_RESULT_UNSUPPORTED, f"no stream of message {message_id}")
            return
        if not interval_us <= MAX_INTERVAL_US:  # NaN, inf
            self._denied(msg, f"interval {interval_us} us is not -1, 0 or at most {MAX_INTERVAL_US:.0f} us")
            return
        links = [self._asker[0]] if self._asker is not None else list(self.links)
        for link in links:
            link.set_interval(message_id, None if interval_us == 0 else
                              0 if interval_us < 0 else max(int(interval_us * 1000), 1_000_000))
        self._ack(msg, M.MAV_RESULT_ACCEPTED)

    def _request_message(self, msg, message_id: int) -> None:
        builder = self._builders.get(message_id)
        reply = builder() if builder else None
        if reply is None:
            self._ack(msg, M.MAV_RESULT_UNSUPPORTED if builder is None else M.MAV_RESULT_TEMPORARILY_REJECTED)
            return
        self._ack(msg, M.MAV_RESULT_ACCEPTED)
        self._send(reply)

    # ----- missions between MAVLink items and K_E -----
    def _mission_item_result(self, item: StoredItem) -> int:
        supported = {M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_DO_CHANGE_SPEED,
                     M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_DELAY, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                     M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE}
        if item.command not in supported:
            self.statustext(4, f"mission refused: item {item.seq} has unsupported command {item.command}")
            return M.MAV_MISSION_UNSUPPORTED
        if item.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND) and item.frame not in (
                M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_MISSION):
            self.statustext(4, f"mission refused: item {item.seq} has unsupported frame {item.frame}")
            return M.MAV_MISSION_UNSUPPORTED_FRAME
        result, why = self._item_parameter_error(item)
        if result == M.MAV_MISSION_ACCEPTED:
            plan, _, _ = self._plan_items(item, self._here(), math.nan)
            why = self.commander.mission_violation(plan)
            result = M.MAV_MISSION_DENIED if why else M.MAV_MISSION_ACCEPTED
        if why:
            self.statustext(4, f"mission refused: item {item.seq}: {why}")
        return result

    def _item_parameter_error(self, item: StoredItem) -> tuple[int, str]:
        """(MAV_MISSION_INVALID_PARAM*, why) for an item whose numbers its command cannot take, else
        (MAV_MISSION_ACCEPTED, "")."""
        if item.command == M.MAV_CMD_DO_CHANGE_SPEED:
            speed, slowest = item.param2, min_cruise_speed(self.stack.params)
            if math.isinf(speed) or 0 < speed < slowest:
                return M.MAV_MISSION_INVALID_PARAM2, f"speed {speed:.3g} m/s, not in [{slowest:.3f}, inf)"
            return M.MAV_MISSION_ACCEPTED, ""
        if item.command not in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND):
            return M.MAV_MISSION_ACCEPTED, ""
        if item.frame != M.MAV_FRAME_LOCAL_NED:
            if not abs(item.x / 1e7) <= 90:
                return M.MAV_MISSION_INVALID_PARAM5_X, f"latitude {item.x / 1e7} deg"
            if not abs(item.y / 1e7) <= 180:
                return M.MAV_MISSION_INVALID_PARAM6_Y, f"longitude {item.y / 1e7} deg"
        if not math.isfinite(item.z):
            return M.MAV_MISSION_INVALID_PARAM7, f"altitude {item.z}"
        if math.isinf(item.param2):
            return M.MAV_MISSION_INVALID_PARAM2, f"acceptance radius {item.param2}"
        if not (math.isnan(item.param4) or abs(item.param4) <= 360):
            return M.MAV_MISSION_INVALID_PARAM4, f"yaw {item.param4} deg"
        return M.MAV_MISSION_ACCEPTED, ""

    def _item_position(self, item: StoredItem, previous: np.ndarray) -> np.ndarray:
        """The item's point in K_E. Global frames take lat/lon in 1e-7 deg; RELATIVE_ALT heights are above
        home; LOCAL_NED takes x, y in 1e-4 m (MISSION_ITEM_INT's scaling) from K_E's origin."""
        home_z = self._home_z()
        f = item.frame
        if f == M.MAV_FRAME_LOCAL_NED:
            return ned_to_enu([item.x / 1e4, item.y / 1e4, item.z])
        if item.x == 0 and item.y == 0:
            east_north = previous[:2]
        else:
            east_north = self.origin.to_local(item.x / 1e7, item.y / 1e7, self.origin.alt_m)[:2]
        z = home_z + item.z if f in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) \
            else item.z - self.origin.alt_m
        return np.array([east_north[0], east_north[1], z])

    def _here(self) -> np.ndarray:
        """Where a mission starts (K_E, m): the reference in flight, else the estimate, else the origin."""
        if self.stack.navigator:
            return self.stack.prefilter.state[0, :3].copy()
        return self.stack.estimate.position if self.stack.estimate is not None else np.zeros(3)

    def _plan_items(self, item: StoredItem, previous: np.ndarray, speed: float):
        """(the commander's items for `item`, the position after it, the cruise speed after it)."""
        if item.command == M.MAV_CMD_DO_CHANGE_SPEED and math.isfinite(item.param2) and item.param2 > 0:
            return [], previous, item.param2
        if item.command == M.MAV_CMD_NAV_WAYPOINT:
            pos = self._item_position(item, previous)
            yaw = math.nan if not math.isfinite(item.param4) else euler_ned_to_enu(0, 0, math.radians(item.param4))[2]
            radius = item.param2 if math.isfinite(item.param2) and item.param2 > 0 else self.stack.params["WPT_RADIUS"]
            return [MissionItem.waypoint(*pos, yaw, item.seq, speed, radius)], pos, speed
        if item.command == M.MAV_CMD_NAV_TAKEOFF:
            h = item.z if item.frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) \
                else self._item_position(item, previous)[2] - self._home_z()
            return [MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, h), math.nan, item.seq)], previous, speed
        if item.command == M.MAV_CMD_NAV_LAND:
            pos = self._item_position(item, previous)
            return [MissionItem(ItemKind.LAND, tuple(pos), math.nan, item.seq)], previous, speed
        if item.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH and self.commander.home is not None:
            h = self.commander.home
            return ([MissionItem.waypoint(h[0], h[1], previous[2], math.nan, -1),
                     MissionItem(ItemKind.LAND, tuple(h), math.nan, item.seq)], previous, speed)
        return [], previous, speed

    def _on_mission_changed(self, items: list[StoredItem]) -> None:
        plan: list[MissionItem] = []
        previous, speed = self._here(), math.nan
        for item in items:
            converted, previous, speed = self._plan_items(item, previous, speed)
            plan += converted
        self.commander.set_mission(plan)
        self.statustext(6, f"mission of {len(items)} items stored")

    def _on_set_current(self, seq: int) -> None:
        plan_index = next((k for k, it in enumerate(self.commander.mission) if it.tag >= seq), 0)
        self.commander.mission_start = plan_index
        self.commander.mission_finished = False

    # ----- telemetry builders (K_E -> NED / FRD here only) -----
    def _time_ms(self) -> int:
        return (self.now_ns // 1_000_000) & 0xFFFFFFFF

    def _time_us(self) -> int:
        return self.now_ns // 1000

    def _heartbeat(self):
        c = self.commander
        status = M.MAV_STATE_ACTIVE if c.armed else M.MAV_STATE_STANDBY
        if c.failsafe:
            status = M.MAV_STATE_CRITICAL
        return self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, modes.base_mode(c.armed),
                                         modes.custom_mode(c.mode), status)

    def _enabled_bits(self) -> int:
        """SENSOR_BITS but the geofence while GF_ACTION is 0 (PX4: present, not enabled)."""
        if self.stack.params["GF_ACTION"] == geofence.ACTION_NONE:
            return SENSOR_BITS & ~M.MAV_SYS_STATUS_GEOFENCE
        return SENSOR_BITS

    def _health_bits(self) -> int:
        c, st = self.commander, self.stack
        healthy = M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        if c._pose_age_s() <= st.params["FS_POS_TIMEOUT"]:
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

    def _battery_remaining(self) -> int:
        v = self.stack.battery_voltage
        if v is None:
            return -1
        cell = v / 4.0
        return clamped((cell - 3.3) / (4.2 - 3.3) * 100.0, 0, 100, -1)

    def _sys_status(self):
        st = self.stack
        mv = clamped(st.battery_voltage * 1000, 0, 65534, 65535) if st.battery_voltage is not None else 65535
        ca = clamped(st.battery_current * 100, *INT16, -1) if st.battery_current is not None else -1
        return self.mav.sys_status_encode(SENSOR_BITS, self._enabled_bits(), self._health_bits(), 0, mv, ca,
                                          self._battery_remaining(), *self.rejects.sys_status_fields())

    def _attitude(self):
        est = self.stack.estimate
        if est is None:
            return None
        roll, pitch, yaw = euler_enu_to_ned(*est.attitude)
        rates = flu_to_frd(est.omega)
        return self.mav.attitude_encode(self._time_ms(), roll, pitch, yaw, *rates)

    def _attitude_quaternion(self):
        est = self.stack.estimate
        if est is None:
            return None
        q = quat_enu_to_ned(quat_from_euler(*est.attitude))
        rates = flu_to_frd(est.omega)
        return self.mav.attitude_quaternion_encode(self._time_ms(), *q, *rates, [0.0, 0.0, 0.0, 0.0])

    def _local_position(self):
        est = self.stack.estimate
        if est is None:
            return None
        p, v = enu_to_ned(est.position), enu_to_ned(est.velocity)
        return self.mav.local_position_ned_encode(self._time_ms(), *p, *v)

    def _global_position(self):
        est = self.stack.estimate
        if est is None:
            return None
        lat, lon, alt = self.origin.to_global(est.position)
        home_z = self._home_z()
        v = enu_to_ned(est.velocity)
        hdg = wrapped(math.degrees(euler_enu_to_ned(*est.attitude)[2]) * 100, 36000)
        return self.mav.global_position_int_encode(
            self._time_ms(), clamped(lat * 1e7, *INT32, 0, round), clamped(lon * 1e7, *INT32, 0, round),
            clamped(alt * 1000, *INT32, 0, round), clamped((est.position[2] - home_z) * 1000, *INT32, 0, round),
            *(clamped(x * 100, *INT16, 0) for x in v), hdg)

    def _gps_raw(self):
        """The positioning system presented as a 3D fix: the estimate's position, with NO_FIX while the
        positioning system is silent."""
        est = self.stack.estimate
        if est is None:
            return None
        fresh = self.commander._pose_age_s() <= self.stack.params["FS_POS_TIMEOUT"]
        lat, lon, alt = self.origin.to_global(est.position)
        v = est.velocity
        speed = float(np.hypot(v[0], v[1]))
        cog = wrapped(math.degrees(math.atan2(v[0], v[1])) * 100, 36000) if speed > 0.05 else 65535
        return self.mav.gps_raw_int_encode(self._time_us(), M.GPS_FIX_TYPE_3D_FIX if fresh else M.GPS_FIX_TYPE_NO_FIX,
                                           clamped(lat * 1e7, *INT32, 0, round), clamped(lon * 1e7, *INT32, 0, round),
                                           clamped(alt * 1000, *INT32, 0, round), 1, 1,
                                           clamped(speed * 100, 0, 65534, 65535), cog, 255)

    def _extended_sys_state(self):
        landed = {LandedState.ON_GROUND: M.MAV_LANDED_STATE_ON_GROUND, LandedState.IN_AIR: M.MAV_LANDED_STATE_IN_AIR,
                  LandedState.TAKEOFF: M.MAV_LANDED_STATE_TAKEOFF, LandedState.LANDING: M.MAV_LANDED_STATE_LANDING}
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed[self.commander.landed_state])

    def _home_point(self) -> np.ndarray | None:
        """Home (K_E, m): where the vehicle was armed; before the first arming, where it is now."""
        if self.commander.home is not None:
            return self.commander.home
        est = self.stack.estimate
        return None if est is None else est.position

    def _home_z(self) -> float:
        """Height (m) that relative altitudes count from: the home HOME_POSITION advertises."""
        home = self._home_point()
        return 0.0 if home is None else float(home[2])

    def _home_position(self):
        home = self._home_point()
        if home is None:
            return None
        lat, lon, alt = self.origin.to_global(home)
        local = enu_to_ned(home)
        q = [1.0, 0.0, 0.0, 0.0]
        return self.mav.home_position_encode(clamped(lat * 1e7, *INT32, 0, round), clamped(lon * 1e7, *INT32, 0, round),
                                             clamped(alt * 1000, *INT32, 0, round), *local, q, 0, 0, 0, self._time_us())

    def _gps_global_origin(self):
        o = self.origin
        return self.mav.gps_global_origin_encode(round(o.lat_deg * 1e7), round(o.lon_deg * 1e7), round(o.alt_m * 1000),
                                                 self._time_us())

    def _battery_status(self):
        st = self.stack
        if st.battery_voltage is None:
            return None
        cell_mv = clamped(st.battery_voltage * 1000 / 4, 0, 65534, 65535)
        cells = [cell_mv] * 4 + [65535] * 6
        current = clamped(st.battery_current * 100, *INT16, -1) if st.battery_current is not None else -1
        return self.mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, cells,
                                              current, -1, -1, self._battery_remaining())

    def _vfr_hud(self):
        est = self.stack.estimate
        if est is None:
            return None
        v = est.velocity
        hdg = wrapped(math.degrees(euler_enu_to_ned(*est.attitude)[2]), 360)
        vmax = self.stack.params["MOT_V_MAX"]
        throttle = clamped(100 * float(np.mean(self.stack.output.volts)) / vmax, *UINT16, 0) if self.stack.armed else 0
        alt_msl = self.origin.alt_m + float(est.position[2])
        return self.mav.vfr_hud_encode(0.0, float(np.hypot(v[0], v[1])), hdg, throttle, alt_msl, float(v[2]))

    def _highres_imu(self):
        """The IMU's last samples rotated into the body frame (FRD); specific force, -g on z at rest."""
        st = self.stack
        if st.last_gyro is None:
            return None
        mount = st.estimator.mount_rot
        gyro = flu_to_frd(mount @ st.last_gyro)
        accel = flu_to_frd(mount @ st.last_accel)
        return self.mav.highres_imu_encode(self._time_us(), *accel, *gyro, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                           0b111111)

    def _estimator_status(self):
        st = self.stack.estimator.state
        if st is None:
            return None
        pos_var = np.diag(st.p2)[6:9]
        flags = (M.ESTIMATOR_ATTITUDE | M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT
                 | M.ESTIMATOR_POS_HORIZ_REL | M.ESTIMATOR_POS_HORIZ_ABS | M.ESTIMATOR_POS_VERT_ABS)
        if self.commander._pose_age_s() > self.stack.params["FS_POS_TIMEOUT"]:
            flags |= M.ESTIMATOR_GPS_GLITCH
        return self.mav.estimator_status_encode(self._time_us(), flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                float(np.sqrt(pos_var[0] + pos_var[1])), float(np.sqrt(pos_var[2])))

    def _servo_output_raw(self):
        volts = self.stack.output.volts
        vmax = self.stack.params["MOT_V_MAX"]
        pwm = [clamped(1000 + 1000 * u / vmax, 1000, 2000, 1000) for u in volts] + [0] * 4
        return self.mav.servo_output_raw_encode(self._time_us() & 0xFFFFFFFF, 0, *pwm)

    def _actuator_output_status(self):
        volts = [float(u) for u in self.stack.output.volts] + [0.0] * 28
        return self.mav.actuator_output_status_encode(self._time_us(), 0b1111, volts)

    def _mission_current(self):
        """MISSION_CURRENT with the execution state MAVSDK's is_mission_finished reads."""
        m = self.missions
        if not m.items:
            m.execution_state = M.MISSION_STATE_NO_MISSION
        elif self.commander.mission_finished:
            m.execution_state = M.MISSION_STATE_COMPLETE
        elif self.commander.mode is Mode.MISSION:
            m.execution_state = M.MISSION_STATE_ACTIVE
        else:
            m.execution_state = M.MISSION_STATE_NOT_STARTED if m.current == 0 else M.MISSION_STATE_PAUSED
        m.mission_mode = 1 if self.commander.mode is Mode.MISSION else 0
        return m.mission_current_msg()

    def _position_target(self):
        """The reference the controller tracks now (the prefilter's output: position, velocity and
        acceleration, and yaw), as PX4 reports its setpoint; nothing while no flight is commanded."""
        if not self.stack.armed or self.stack.navigator is None:
            return None
        ref = self.stack.prefilter.state
        p, v, a = enu_to_ned(ref[0, :3]), enu_to_ned(ref[1, :3]), enu_to_ned(ref[2, :3])
        yaw = euler_enu_to_ned(0.0, 0.0, float(ref[0, 3]))[2]
        mask = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        return self.mav.position_target_local_ned_encode(self._time_ms(), M.MAV_FRAME_LOCAL_NED, mask, *p, *v, *a,
                                                         yaw, 0.0)

    def _attitude_target(self):
        """The attitude reference of the position loop (phi_d, theta_d, psi_d) and the commanded lift f as
        a fraction of max_lift (MAVLink's normalised thrust); body-rate fields unused. In flight only."""
        if not self.stack.armed or self.stack.navigator is None:
            return None
        out = self.stack.output
        q = quat_enu_to_ned(quat_from_euler(*out.attitude_ref))
        mask = (M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
        return self.mav.attitude_target_encode(self._time_ms(), mask, q, 0.0, 0.0, 0.0, out.lift / self.stack.max_lift)

    def _measured_thrust(self):
        """NAMED_VALUE_FLOAT "THR_MEAS": the lift b sum(Omega^2) of the measured rotor speeds, normalised
        like ATTITUDE_TARGET's thrust, so a ground station can plot commanded against achieved thrust."""
        if not self.stack.armed:
            return None
        return self.mav.named_value_float_encode(self._time_ms(), b"THR_MEAS", self.stack.measured_lift / self.stack.max_lift)

    def _autopilot_version(self):
        uid = 0x5155_4144_0000_0000 | self.system_id  # "QUAD" + system id
        return self.mav.autopilot_version_encode(CAPABILITIES, SOFTWARE_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                 0x1209, 0x0001, uid, [0] * 18)
