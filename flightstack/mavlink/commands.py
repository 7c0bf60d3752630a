"""COMMAND_LONG and COMMAND_INT: every command addressed to the vehicle is answered with one COMMAND_ACK.
Parameters that are not what the command takes (NaN where a number is needed, inf, out of range, not whole)
are DENIED with the reason in a STATUSTEXT, as are the commander's refusals (its `Verdict`s); MAVSDK's NaN
for unset parameters keeps its meaning."""

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as M

from flightstack.commander import Verdict
from flightstack.guidance.flight_plan import MAX_CRUISE_SPEED, SPEED_PER_SPACING, min_cruise_speed
from flightstack.mavlink import modes
from flightstack.mavlink.home import RELATIVE_ALT_FRAMES, home_height
from flightstack.mavlink.numbers import whole
from flightstack.mavlink.telemetry import position, status
from flightstack.mavlink.telemetry.streams import BY_ID
from frames.ned import euler_ned_to_enu

if TYPE_CHECKING:
    from flightstack.mavlink.endpoint import VehicleEndpoint

FORCE_MAGIC = 21196  # ARM_DISARM param2 that forces (PX4, MAVSDK's kill)
MAX_INTERVAL_US = 3.6e9  # SET_MESSAGE_INTERVAL: an hour at most
MESSAGE_ID_MAX = 2**24 - 1  # MAVLink 2 message ids are 24 bits
MISSION_SEQ_MAX = 2**16 - 1
GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


class CommandHandler:
    """The commands of one vehicle endpoint, answered on the link that asked."""

    def __init__(self, endpoint: "VehicleEndpoint"):
        self.endpoint = endpoint

    def command_long(self, msg) -> None:
        self.command(msg, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7),
                     M.MAV_FRAME_GLOBAL)

    def command_int(self, msg) -> None:
        """COMMAND_INT's x, y are latitude and longitude in 1e-7 deg in the global frames."""
        x, y = msg.x, msg.y
        if msg.frame in GLOBAL_FRAMES:
            x, y = x / 1e7, y / 1e7
        self.command(msg, (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z), msg.frame)

    def _ack(self, msg, result: int, text: str = "") -> None:
        ep = self.endpoint
        ep.send(ep.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()),
                msg.get_srcSystem(), msg.get_srcComponent())
        if text:
            ep.statustext(M.MAV_SEVERITY_WARNING if result != M.MAV_RESULT_ACCEPTED else M.MAV_SEVERITY_INFO, text)

    def _verdict(self, msg, verdict: Verdict, what: str) -> None:
        if verdict.accepted:
            self._ack(msg, M.MAV_RESULT_ACCEPTED)
        else:
            self._ack(msg, M.MAV_RESULT_DENIED, f"{what} denied: {verdict.reason}")

    def _denied(self, msg, text: str) -> None:
        self._ack(msg, M.MAV_RESULT_DENIED, f"command {msg.command} denied: {text}")

    def command(self, msg, p, frame: int) -> None:
        """One command with its seven parameters `p` (x, y in degrees in the global frames) in `frame`."""
        cmd, c = msg.command, self.endpoint.commander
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
            if seq is not None and self.endpoint.missions.command_set_current(seq):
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
            self.endpoint.send(status.autopilot_version(self.endpoint))
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            home = position.home_position(self.endpoint)
            self._ack(msg, M.MAV_RESULT_ACCEPTED if home else M.MAV_RESULT_TEMPORARILY_REJECTED)
            if home:
                self.endpoint.send(home)
        else:
            self._ack(msg, M.MAV_RESULT_UNSUPPORTED, f"command {cmd} unsupported")

    def _takeoff_height(self, altitude: float, frame: int) -> float | None:
        """NAV_TAKEOFF's param7 as a height above home: NaN takes MIS_TAKEOFF_ALT (MAVSDK sends NaN); a value
        below home's altitude is read as relative (MAVProxy sends `takeoff 1.5` as 1.5), else AMSL; an
        infinite one stays infinite, for the commander to refuse."""
        if math.isnan(altitude):
            return None
        home_alt = self.endpoint.origin.alt_m + home_height(self.endpoint.commander)
        if frame in RELATIVE_ALT_FRAMES or altitude < home_alt:
            return altitude
        return altitude - home_alt

    def _reposition(self, msg, p, frame: int) -> None:
        ep = self.endpoint
        here = ep.stack.prefilter.state[0, :3]
        lat, lon, alt = p[4], p[5], p[6]
        target = here.copy()
        if not (abs(lat) <= 90 or math.isnan(lat)) or not (abs(lon) <= 180 or math.isnan(lon)):
            self._denied(msg, f"latitude {lat} or longitude {lon} out of range")
            return
        if math.isfinite(lat) and math.isfinite(lon) and (lat, lon) != (0, 0):
            target[:2] = ep.origin.to_local(lat, lon, ep.origin.alt_m)[:2]
        if math.isfinite(alt):
            home_z = home_height(ep.commander)
            target[2] = home_z + alt if frame in RELATIVE_ALT_FRAMES else alt - ep.origin.alt_m
        if math.isinf(alt) or not (math.isnan(p[3]) or abs(p[3]) <= 360):
            self._denied(msg, f"altitude {alt} m or yaw {p[3]} deg out of range")
            return
        yaw = None if math.isnan(p[3]) else euler_ned_to_enu(0.0, 0.0, math.radians(p[3]))[2]
        self._verdict(msg, ep.commander.reposition(target, yaw), "reposition")

    def _change_speed(self, msg, speed: float) -> None:
        """DO_CHANGE_SPEED: the cruise speed comes from the waypoint spacing (flightstack.guidance.flight_plan's
        SPEED_PER_SPACING), so NAV_WP_SPACING becomes speed / 0.86 1/s; outside [0.043, 0.7] m/s it is refused."""
        if math.isnan(speed) or (math.isfinite(speed) and speed <= 0):
            self._ack(msg, M.MAV_RESULT_ACCEPTED)  # -1 (or NaN): no change
            return
        params = self.endpoint.stack.params
        slowest = min_cruise_speed(params)
        if not slowest <= speed <= MAX_CRUISE_SPEED:
            self._ack(msg, M.MAV_RESULT_DENIED,
                      f"speed {speed:.3g} m/s denied: between {slowest:.3f} and {MAX_CRUISE_SPEED} m/s")
            return
        params.set("NAV_WP_SPACING", speed / SPEED_PER_SPACING)
        self._ack(msg, M.MAV_RESULT_ACCEPTED)

    def _set_interval(self, msg, message_id: int, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL for the asking link only (0: its default, -1: off, at most one per 1 ms)."""
        if message_id not in BY_ID or message_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._ack(msg, M.MAV_RESULT_UNSUPPORTED, f"no stream of message {message_id}")
            return
        if not interval_us <= MAX_INTERVAL_US:  # NaN, inf
            self._denied(msg, f"interval {interval_us} us is not -1, 0 or at most {MAX_INTERVAL_US:.0f} us")
            return
        for link in self.endpoint.asking_links():
            link.set_interval(message_id, None if interval_us == 0 else
                              0 if interval_us < 0 else max(int(interval_us * 1000), 1_000_000))
        self._ack(msg, M.MAV_RESULT_ACCEPTED)

    def _request_message(self, msg, message_id: int) -> None:
        stream = BY_ID.get(message_id)
        reply = stream.build(self.endpoint) if stream else None
        if reply is None:
            self._ack(msg, M.MAV_RESULT_UNSUPPORTED if stream is None else M.MAV_RESULT_TEMPORARILY_REJECTED)
            return
        self._ack(msg, M.MAV_RESULT_ACCEPTED)
        self.endpoint.send(reply)

