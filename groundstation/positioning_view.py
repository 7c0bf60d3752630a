"""The positioning service in the ground station: its health, from its MAVLink messages (any system's component
197, MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY; positioning/service_link.py), and in the 3D view each sensor unit's
rays to the markers it reported.

The service reports, per vehicle K: HZ_K (poses per second of readings time), LAT_MS_K (median ms from the
readings' arrival to the pose leaving), SEEN_K (bit 4 s + m: unit s reported marker m); POS_HZ, POS_LAT_MS
for its slowest vehicle; the frames it rejected since it started, REJ_WIRE, REJ_TIME, REJ_UNIT and LATE; and
REJ_READ, the readings it left out of the poses as outliers.
A ray joins unit s's pinhole to marker m of vehicle K placed at the vehicle's own pose (LOCAL_POSITION_NED,
ATTITUDE_QUATERNION), K_E, m.
"""

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as M

from frames.rotations import rot_from_quat
from groundstation.scene import SENSOR_UNITS, vehicle_color
from groundstation.vehicle_state import mavlink_text

#: Section 3.6's LED markers, body FLU (m) from the CoG, in the service's order (front, left, rear, right).
MARKERS_BODY = np.array([[0.1, 0.0, 0.03], [0.0, 0.1, 0.03], [-0.1, 0.0, 0.03], [0.0, -0.1, 0.03]])
RAYS_REDRAW_S = 0.1  # the rays are one line-segment node, resent whole at most 10 times a second
STALE_S = 2.0  # a vehicle's SEEN older than this draws no rays
#: The service's counts of rejected frames (positioning/service_link.py), as the panel names them.
REJECTED = {"REJ_WIRE": "malformed", "REJ_TIME": "implausible time", "REJ_UNIT": "unknown unit", "LATE": "late"}


@dataclass
class VehicleHealth:
    rate_hz: float = math.nan
    latency_ms: float = math.nan
    seen: int = 0  # bit 4 s + m
    seen_s: float | None = None  # ground-station clock of the last SEEN

    def markers_seen(self) -> int:
        """Markers reported by at least one unit."""
        n, union = len(MARKERS_BODY), 0
        for s in range(32 // n):
            union |= self.seen >> (n * s) & ((1 << n) - 1)
        return bin(union).count("1")


class PositioningHealth:
    """The service as its messages describe it."""

    def __init__(self):
        self.system_id: int | None = None
        self.last_heartbeat_s: float | None = None
        self.rate_hz = math.nan  # the slowest vehicle's
        self.latency_ms = math.nan  # the worst vehicle's
        self.vehicles: dict[int, VehicleHealth] = {}
        self.rejected: dict[str, int] = {}  # REJ_WIRE, REJ_TIME, REJ_UNIT, LATE: frames since the service started
        self.outlying_readings = 0  # REJ_READ: readings since the service started

    def handle(self, msg, now_s: float) -> bool:
        """Take one message; False if it is not the service's."""
        if msg.get_srcComponent() != M.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY:
            return False
        self.system_id = msg.get_srcSystem()
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.last_heartbeat_s = now_s
        elif kind in ("NAMED_VALUE_FLOAT", "NAMED_VALUE_INT"):
            name = mavlink_text(msg.name)
            if name == "POS_HZ":
                self.rate_hz = msg.value
            elif name == "POS_LAT_MS":
                self.latency_ms = msg.value
            elif name in REJECTED:
                self.rejected[name] = int(msg.value)
            elif name == "REJ_READ":
                self.outlying_readings = int(msg.value)
            else:
                field, _, sid = name.rpartition("_")
                if sid.isdigit():
                    v = self.vehicles.setdefault(int(sid), VehicleHealth())
                    if field == "HZ":
                        v.rate_hz = msg.value
                    elif field == "LAT_MS":
                        v.latency_ms = msg.value
                    elif field == "SEEN":
                        v.seen, v.seen_s = int(msg.value), now_s
        return True

    def markdown(self, now_s: float) -> str:
        if self.last_heartbeat_s is None:
            return "positioning service: not heard"
        lines = [f"positioning service {self.system_id}: heartbeat {now_s - self.last_heartbeat_s:.1f} s ago, "
                 f"slowest {self.rate_hz:.1f} Hz, worst latency {self.latency_ms:.2f} ms", "",
                 "| # | rate | latency | markers | rays |", "|---|---|---|---|---|"]
        for sid, v in sorted(self.vehicles.items()):
            lines.append(f"| {sid} | {v.rate_hz:.1f} Hz | {v.latency_ms:.2f} ms | {v.markers_seen()}/{len(MARKERS_BODY)} | "
                         f"{bin(v.seen).count('1')} |")
        if any(self.rejected.values()):
            lines += ["", "frames rejected: " + ", ".join(f"{self.rejected.get(name, 0)} {label}"
                                                          for name, label in REJECTED.items())]
        if self.outlying_readings:
            lines += ["", f"readings left out as outliers: {self.outlying_readings}"]
        return "\n".join(lines)


def rays(units, poses: dict[int, tuple], seen: dict[int, int]) -> tuple[np.ndarray, list[int]]:
    """Segments (n, 2, 3) from unit pinholes (K_E, m) to the markers they see and the vehicle of each: poses
    system id -> (position m, quaternion w x y z FLU in K_E), seen system id -> bitmask (bit 4 s + m)."""
    segments, owners = [], []
    for sid, mask in sorted(seen.items()):
        if sid not in poses or not mask or not np.all(np.isfinite(poses[sid][0])):
            continue
        position, quaternion = poses[sid]
        markers = np.asarray(position, float) + MARKERS_BODY @ rot_from_quat(np.asarray(quaternion, float)).T
        for s, unit in enumerate(units):
            for m, marker in enumerate(markers):
                if mask >> (len(MARKERS_BODY) * s + m) & 1:
                    segments.append([unit, marker])
                    owners.append(sid)
    return np.array(segments, float).reshape(-1, 2, 3), owners


class PositioningView:
    """The service's health and, in the scene, the rays; `handle` takes the link's non-autopilot messages."""

    def __init__(self, scene, units=SENSOR_UNITS):
        self.scene, self.units = scene, [np.asarray(u, float) for u in units]
        self.health = PositioningHealth()
        self._drawn_s = -math.inf
        self._handle = None

    def handle(self, msg, now_s: float) -> None:
        self.health.handle(msg, now_s)

    def draw(self, poses: dict[int, tuple], now_s: float) -> None:
        """Redraw the rays (at most every RAYS_REDRAW_S) for the vehicles' poses (system id -> (position m,
        quaternion), K_E); vehicles whose SEEN is stale draw none."""
        if now_s - self._drawn_s < RAYS_REDRAW_S:
            return
        self._drawn_s = now_s
        seen = {sid: v.seen for sid, v in self.health.vehicles.items()
                if v.seen_s is not None and now_s - v.seen_s <= STALE_S}
        segments, owners = rays(self.units, poses, seen)
        if not len(segments):
            if self._handle is not None:
                self._handle.remove()
                self._handle = None
            return
        colors = np.repeat(np.array([vehicle_color(sid) for sid in owners], np.uint8)[:, None, :], 2, axis=1)
        self._handle = self.scene.add_line_segments("/positioning/rays", segments, colors, thickness=0.004)
