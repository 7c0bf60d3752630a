"""The ground station's one MAVLink link: a UDP socket that hears every vehicle and keeps, per system id,
its state, its parameter, command, mission and log clients. `GroundLink` is sockets-and-clock only; the
protocol logic lives in the classes it holds (and is tested without it)."""

import socket
import time
from typing import Callable

from pymavlink.dialects.v20 import common as M

from groundstation.command_client import CommandClient
from groundstation.log_client import LogClient
from groundstation.mission_client import MissionClient
from groundstation.param_client import ParamClient
from groundstation.vehicle_state import StatusLine, VehicleState

GCS_SYSTEM_ID, GCS_COMPONENT_ID = 255, 190
SIGNING_EPOCH_S = 1_420_070_400  # MAVLink 2 signing timestamps count 10 us from 2015-01-01 UTC
#: Telemetry the ground station asks the focused vehicle for (SET_MESSAGE_INTERVAL), as QGroundControl does: poses
#: above the 3D view's 30 Hz, the tuning plots' series at 25 Hz.
STREAM_RATES_HZ = {
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 25.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 25.0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 25.0,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 25.0,
}
#: What every vehicle but the focused one (`GroundLink.focus`, the one the panels show; with none focused, every
#: vehicle is asked for STREAM_RATES_HZ) is asked for: its pose for
#: the 3D view and, at their defaults, its status and setpoint; the tuning plots' series and what no panel shows
#: off (0 Hz). With 25 vehicles these were 100 of each vehicle's 240 messages a second, and reading MAVLink
#: most of the ground station's CPU.
FLEET_STREAM_RATES_HZ = {
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0.0,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 0.0,
    M.MAVLINK_MSG_ID_HIGHRES_IMU: 0.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 0.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 0.0,
    M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 0.0,
}


class Vehicle:
    """One vehicle as the ground station sees it."""

    def __init__(self, system_id: int, mav: M.MAVLink, send: Callable):
        self.mav, self.send = mav, send  # for messages no client owns (offboard setpoints)
        self.state = VehicleState(system_id)
        self.params = ParamClient(mav, send, system_id)
        self.commands = CommandClient(mav, send, system_id)
        self.missions = MissionClient(mav, send, system_id)
        self.logs = LogClient(mav, send, system_id)


class GroundLink:
    def __init__(self, bind: tuple[str, int] = ("127.0.0.1", 14550),
                 on_status: Callable[[int, StatusLine], None] | None = None, recorder=None,
                 on_component: Callable[[object, float], None] | None = None, target: tuple[str, int] | None = None,
                 signing_key: bytes | None = None):
        """recorder: a groundstation.telemetry_log.TelemetryRecorder given every message received, or None.
        on_component(message, now_s) takes the messages of components other than an autopilot (component 1),
        e.g. the positioning service's (system 200, component 197): they are not vehicles.
        target: where to send first (udpout:), bind being then an ephemeral port: our heartbeat goes there
        until a vehicle answers from it; None listens on bind for vehicles to call (udpin:).
        signing_key: see `use_signing_key`."""
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.mav = M.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self.mav.robust_parsing = True
        self.vehicles: dict[int, Vehicle] = {}
        self.on_status = on_status
        self.on_component = on_component
        self.recorder = recorder
        self.target = target
        self.focused: int | None = None  # the vehicle asked for every stream (STREAM_RATES_HZ); None: every vehicle
        self._next_heartbeat_s = 0.0
        self.use_signing_key(signing_key)

    def vehicle(self, system_id: int) -> Vehicle:
        if system_id not in self.vehicles:
            self.vehicles[system_id] = Vehicle(system_id, self.mav, lambda msg, s=system_id: self.send(s, msg))
        return self.vehicles[system_id]

    def focus(self, system_id: int | None, now_s: float) -> None:
        """Ask `system_id` for every stream (STREAM_RATES_HZ) and the others for the fleet's
        (FLEET_STREAM_RATES_HZ): each vehicle whose set changes; vehicles not heard yet are asked when they are."""
        before = {sid: self._rates(sid) for sid in self.vehicles}
        self.focused = system_id
        for sid, rates in before.items():
            if self._rates(sid) is not rates:
                self._request_streams(sid, now_s)

    def _rates(self, system_id: int) -> dict[int, float]:
        return STREAM_RATES_HZ if self.focused in (None, system_id) else FLEET_STREAM_RATES_HZ

    def _request_streams(self, system_id: int, now_s: float) -> None:
        """SET_MESSAGE_INTERVAL for each stream the vehicle is to send (0 Hz: off, -1 us)."""
        for message_id, hz in self._rates(system_id).items():
            self.vehicles[system_id].commands.command(M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                                      [message_id, 1e6 / hz if hz > 0 else -1], now_s)

    def send(self, system_id: int, msg) -> None:
        address = self.vehicles[system_id].state.address if system_id in self.vehicles else None
        if address is not None:
            if self.mav.signing.sign_outgoing:
                self._advance_signing_timestamp()
            self.sock.sendto(msg.pack(self.mav), address)
            self.mav.seq = (self.mav.seq + 1) % 256  # pack() does not advance it (MAVLink.send would)

    def use_signing_key(self, key: bytes | None) -> None:
        """Sign every message sent with the 32-byte MAVLink 2 key (None: unsigned), as mavutil's setup_signing
        does. Everything received is still accepted, as MAVProxy's default: frames that verify with the key
        have get_signed(), vehicles that do not sign stay visible."""
        s = self.mav.signing
        s.secret_key, s.sign_outgoing = key, key is not None
        s.allow_unsigned_callback = None if key is None else (lambda mav, message_id: True)

    def _advance_signing_timestamp(self) -> None:
        """Timestamps at least the wall clock's (pymavlink adds one per frame only), so that a vehicle never
        takes ours for more than a minute stale (MAVProxy does the same every 10 s; we do it per frame)."""
        s = self.mav.signing
        s.timestamp = max(s.timestamp, int((time.time() - SIGNING_EPOCH_S) * 100_000))

    def setup_signing(self, system_id: int, key: bytes | None) -> None:
        """SETUP_SIGNING to a vehicle (signed with our key, if any, as a vehicle with signing on requires),
        then sign with `key` from now on; None sends the all-zero key, which turns the vehicle's signing off."""
        self._advance_signing_timestamp()
        self.send(system_id, self.mav.setup_signing_encode(system_id, M.MAV_COMP_ID_AUTOPILOT1, list(key or bytes(32)),
                                                           self.mav.signing.timestamp if key else 0))
        self.use_signing_key(key)

    def poll(self, now_s: float | None = None, max_datagrams: int | None = None) -> int:
        """Read and dispatch every waiting datagram (at most max_datagrams), run the clients' timers, send our
        heartbeat (1 Hz)."""
        now_s = time.monotonic() if now_s is None else now_s
        n = datagrams = 0
        while max_datagrams is None or datagrams < max_datagrams:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue
            datagrams += 1
            for msg in self.mav.parse_buffer(data) or []:
                if self.recorder is not None:
                    self.recorder.record(msg, time.time_ns())
                self._dispatch(msg, addr, now_s)
                n += 1
        if self.recorder is not None:
            self.recorder.flush_if_due()
        for v in self.vehicles.values():
            v.params.tick(now_s)
            v.commands.tick(now_s)
            v.missions.tick(now_s)
            v.logs.tick(now_s)
        if now_s >= self._next_heartbeat_s:
            self._next_heartbeat_s = now_s + 1.0
            hb = self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
            for sid in self.vehicles:
                self.send(sid, hb)
            if self.target is not None and all(v.state.address != self.target for v in self.vehicles.values()):
                try:
                    self.sock.sendto(hb.pack(self.mav), self.target)
                except (BlockingIOError, ConnectionRefusedError):
                    pass
                self.mav.seq = (self.mav.seq + 1) % 256
        return n

    def _dispatch(self, msg, addr, now_s: float) -> None:
        if msg.get_type() == "BAD_DATA":
            return
        if msg.get_srcComponent() != M.MAV_COMP_ID_AUTOPILOT1:
            if self.on_component is not None:
                self.on_component(msg, now_s)
            return
        new = msg.get_srcSystem() not in self.vehicles
        v = self.vehicle(msg.get_srcSystem())
        v.state.address = addr
        if new:
            self._request_streams(v.state.system_id, now_s)
        line = v.state.apply(msg, now_s)
        if line is not None and self.on_status:
            self.on_status(v.state.system_id, line)
        (v.params.handle(msg, now_s) or v.commands.handle(msg, now_s) or v.missions.handle(msg, now_s)
         or v.logs.handle(msg, now_s))

    def close(self) -> None:
        self.sock.close()
