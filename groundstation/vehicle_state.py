"""What the ground station knows of one vehicle, kept up to date from its MAVLink messages.

Everything is converted to quadstack's frames on the way in (frames.ned): positions in K_E (ENU, +y
north), attitudes as FLU-in-ENU, so the 3D view and the plots never see NED.
"""

import collections
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as M

from frames.ned import GeoOrigin, euler_ned_to_enu, ned_to_enu, quat_ned_to_enu
from frames.rotations import euler_from_quat

PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
PX4_AUTO = {1: "READY", 2: "TAKEOFF", 3: "HOLD", 4: "MISSION", 5: "RTL", 6: "LAND"}
HISTORY = 6000  # samples per series kept for the tuning plots: 2 min at 50 Hz
#: Time series for the tuning plots, each (vehicle time s, value): estimates and the setpoints they track.
#: position/velocity m, m/s in K_E; attitude (roll, pitch, yaw) rad, FLU in ENU; thrust as a fraction of
#: the vehicle's maximum (ATTITUDE_TARGET's normalisation; the estimate is its THR_MEAS).
SERIES = ("position", "position_sp", "velocity", "velocity_sp", "attitude", "attitude_sp", "thrust", "thrust_sp")
LANDED = {M.MAV_LANDED_STATE_UNDEFINED: "unknown", M.MAV_LANDED_STATE_ON_GROUND: "on ground",
          M.MAV_LANDED_STATE_IN_AIR: "in air", M.MAV_LANDED_STATE_TAKEOFF: "taking off",
          M.MAV_LANDED_STATE_LANDING: "landing"}


def px4_mode_name(custom_mode: int) -> str:
    """HOLD, MISSION, OFFBOARD, ... from PX4's custom_mode (main mode bits 16-23, sub-mode 24-31)."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == 4:
        return PX4_AUTO.get(sub, f"AUTO.{sub}")
    return PX4_MAIN.get(main, f"MODE {main}")


def mavlink_text(raw) -> str:
    """A MAVLink char array as text (pymavlink gives str or bytes, NUL-padded)."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]


@dataclass
class StatusLine:
    time_s: float  # wall clock of the ground station
    severity: int
    text: str


@dataclass
class VehicleState:
    system_id: int
    address: tuple | None = None
    last_heartbeat_s: float | None = None
    armed: bool = False
    mode: str = "unknown"
    system_status: int = 0
    landed: str = "unknown"
    time_boot_ms: int = 0
    position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # m, K_E
    velocity: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # m/s, K_E
    attitude: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))  # roll, pitch, yaw (rad), ENU/FLU
    quaternion: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))  # (w, x, y, z) FLU in ENU
    home: np.ndarray | None = None  # m, K_E (from HOME_POSITION's local x, y, z)
    origin: GeoOrigin | None = None  # WGS84 position of K_E's origin (from GPS_GLOBAL_ORIGIN)
    setpoint: np.ndarray | None = None  # m, K_E: the reference the vehicle tracks (POSITION_TARGET_LOCAL_NED)
    series: dict = field(default_factory=lambda: {k: collections.deque(maxlen=HISTORY) for k in SERIES})
    battery_voltage: float | None = None  # V
    battery_percent: int | None = None
    sensors_health: int = 0
    estimator_flags: int = 0
    mission_current: int = -1
    mission_total: int = 0
    statustext: collections.deque = field(default_factory=lambda: collections.deque(maxlen=200))
    pose_updates: int = 0  # LOCAL_POSITION_NED and ATTITUDE_QUATERNION messages applied
    received: int = 0
    lost: int = 0
    _last_seq: int | None = None
    _chunks: dict = field(default_factory=dict)

    @property
    def packet_loss(self) -> float:
        """Fraction of the vehicle's packets that never arrived (from the MAVLink sequence numbers)."""
        total = self.received + self.lost
        return self.lost / total if total else 0.0

    @property
    def positioning_ok(self) -> bool:
        return bool(self.sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS)

    @property
    def estimator_ok(self) -> bool:
        return bool(self.sensors_health & M.MAV_SYS_STATUS_AHRS)

    @property
    def prearm_ok(self) -> bool:
        return bool(self.sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)

    def apply(self, msg, now_s: float) -> StatusLine | None:
        """Update from one message of this vehicle (component 1); returns a completed STATUSTEXT line."""
        self._count(msg)
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.last_heartbeat_s = now_s
            self.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            if not self.armed:
                self.setpoint = None
            self.mode = px4_mode_name(msg.custom_mode) if msg.autopilot == M.MAV_AUTOPILOT_PX4 else f"custom {msg.custom_mode}"
            self.system_status = msg.system_status
        elif kind == "LOCAL_POSITION_NED":
            self.time_boot_ms = msg.time_boot_ms
            self.position = ned_to_enu([msg.x, msg.y, msg.z])
            self.velocity = ned_to_enu([msg.vx, msg.vy, msg.vz])
            self.pose_updates += 1
            self._record("position", msg.time_boot_ms, self.position)
            self._record("velocity", msg.time_boot_ms, self.velocity)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            self.setpoint = ned_to_enu([msg.x, msg.y, msg.z])
            self._record("position_sp", msg.time_boot_ms, self.setpoint)
            self._record("velocity_sp", msg.time_boot_ms, ned_to_enu([msg.vx, msg.vy, msg.vz]))
        elif kind == "ATTITUDE":
            self.attitude = np.array(euler_ned_to_enu(msg.roll, msg.pitch, msg.yaw))
            self._record("attitude", msg.time_boot_ms, self.attitude)
        elif kind == "ATTITUDE_TARGET":
            self._record("attitude_sp", msg.time_boot_ms, np.array(euler_from_quat(quat_ned_to_enu(msg.q))))
            self._record("thrust_sp", msg.time_boot_ms, msg.thrust)
        elif kind == "NAMED_VALUE_FLOAT" and mavlink_text(msg.name) == "THR_MEAS":
            self._record("thrust", msg.time_boot_ms, msg.value)
        elif kind == "ATTITUDE_QUATERNION":
            self.quaternion = quat_ned_to_enu([msg.q1, msg.q2, msg.q3, msg.q4])
            self.pose_updates += 1
        elif kind == "HOME_POSITION":
            self.home = ned_to_enu([msg.x, msg.y, msg.z])
        elif kind == "GPS_GLOBAL_ORIGIN":
            self.origin = GeoOrigin(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000)
        elif kind == "EXTENDED_SYS_STATE":
            self.landed = LANDED.get(msg.landed_state, "unknown")
        elif kind == "SYS_STATUS":
            self.sensors_health = msg.onboard_control_sensors_health
            self.battery_voltage = msg.voltage_battery / 1000 if msg.voltage_battery != 65535 else None
            self.battery_percent = msg.battery_remaining if msg.battery_remaining >= 0 else None
        elif kind == "ESTIMATOR_STATUS":
            self.estimator_flags = msg.flags
        elif kind == "MISSION_CURRENT":
            self.mission_current = msg.seq
            self.mission_total = msg.total if msg.total != 65535 else 0
        elif kind == "STATUSTEXT":
            return self._statustext(msg, now_s)
        return None

    def _record(self, series: str, time_boot_ms: int, value) -> None:
        self.series[series].append((time_boot_ms / 1000.0, value))

    def _count(self, msg) -> None:
        seq = msg.get_seq()
        if self._last_seq is not None:
            self.lost += (seq - self._last_seq - 1) % 256
        self._last_seq = seq
        self.received += 1

    def _statustext(self, msg, now_s: float) -> StatusLine | None:
        text = mavlink_text(msg.text)
        if msg.id:  # a chunked text: complete when a chunk is shorter than 50 characters
            parts = self._chunks.setdefault(msg.id, {})
            parts[msg.chunk_seq] = text
            if len(text) == 50:
                return None
            text = "".join(parts[k] for k in sorted(parts))
            del self._chunks[msg.id]
        line = StatusLine(now_s, msg.severity, text)
        self.statustext.append(line)
        return line
