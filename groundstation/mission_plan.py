"""The mission as the ground station edits it, in K_E (ENU, m, origin on the floor at the room's centre), and
its conversion to and from MISSION_ITEM_INT (frames.ned does the ENU <-> NED swap).

Uploads use MAV_FRAME_LOCAL_NED, whose origin is K_E's: x (north), y (east) in 1e-4 m, z (down) in m. Yaw in
the plan is an ENU heading (deg, counter-clockwise from east), in the items a NED one (deg, clockwise from
north); NaN means none. Downloads also read the global frames, through the vehicle's GPS_GLOBAL_ORIGIN.
"""

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as M

from frames.ned import GeoOrigin, enu_to_ned, euler_enu_to_ned, euler_ned_to_enu, ned_to_enu
from groundstation.mission_client import MissionItemInt

KINDS = {"waypoint": M.MAV_CMD_NAV_WAYPOINT, "takeoff": M.MAV_CMD_NAV_TAKEOFF, "land": M.MAV_CMD_NAV_LAND}
COMMAND_KINDS = {command: kind for kind, command in KINDS.items()}
GLOBAL_ABSOLUTE = {M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT}  # z: m above mean sea level
GLOBAL_RELATIVE = {M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}  # z: m above home
LOCAL_SCALE = 1e4  # MISSION_ITEM_INT's x, y per metre in local frames
GLOBAL_SCALE = 1e7  # its x, y per degree in global frames


@dataclass
class PlanWaypoint:
    """One step of the plan: fly to `position` (m, K_E); take off to its height; or land at its x, y.
    radius_m: acceptance radius (NaN: the vehicle's default); yaw_deg: ENU heading (NaN: none)."""

    position: np.ndarray
    kind: str
    radius_m: float = math.nan
    yaw_deg: float = math.nan

    def __post_init__(self):
        self.position = np.asarray(self.position, dtype=float).reshape(3)
        if self.kind not in KINDS:
            raise ValueError(f"kind {self.kind!r} is none of {sorted(KINDS)}")


def yaw_enu_to_ned_deg(yaw_deg: float) -> float:
    """ENU heading (deg) as NED heading (deg, in [-180, 180)); NaN stays NaN."""
    if not math.isfinite(yaw_deg):
        return math.nan
    return math.degrees(euler_enu_to_ned(0.0, 0.0, math.radians(yaw_deg))[2])


def yaw_ned_to_enu_deg(yaw_deg: float) -> float:
    """Inverse of yaw_enu_to_ned_deg."""
    if not math.isfinite(yaw_deg):
        return math.nan
    return math.degrees(euler_ned_to_enu(0.0, 0.0, math.radians(yaw_deg))[2])


def plan_to_items(plan: list[PlanWaypoint]) -> list[MissionItemInt]:
    """MAV_FRAME_LOCAL_NED items, seq 0..n-1, the first one current. Acceptance radius in param2 (0: the
    vehicle's default), NED yaw (deg) in param4."""
    items = []
    for seq, wp in enumerate(plan):
        north, east, down = enu_to_ned(wp.position)
        radius = wp.radius_m if wp.kind == "waypoint" and math.isfinite(wp.radius_m) else 0.0
        items.append(MissionItemInt(seq, M.MAV_FRAME_LOCAL_NED, KINDS[wp.kind], current=int(seq == 0),
                                    param2=float(radius), param4=yaw_enu_to_ned_deg(wp.yaw_deg),
                                    x=round(north * LOCAL_SCALE), y=round(east * LOCAL_SCALE), z=float(down)))
    return items


def items_to_plan(items: list[MissionItemInt], origin: GeoOrigin | None, home_z: float) -> list[PlanWaypoint]:
    """The plan of a downloaded mission. home_z (m, K_E) is the height RELATIVE_ALT frames count from; origin
    (the vehicle's GPS_GLOBAL_ORIGIN) places global items. Items without a position (DO_CHANGE_SPEED, RTL, ...)
    are left out. A global item at lat = lon = 0 has no horizontal position: it takes the previous item's (K_E's
    origin for the first), as the vehicle does. ValueError for a global item without an origin or an
    unsupported frame."""
    plan: list[PlanWaypoint] = []
    for item in items:
        kind = COMMAND_KINDS.get(item.command)
        if kind is None:
            continue
        previous = plan[-1].position if plan else np.zeros(3)
        position = _item_position(item, origin, home_z, previous)
        radius = item.param2 if kind == "waypoint" and math.isfinite(item.param2) and item.param2 > 0 else math.nan
        plan.append(PlanWaypoint(position, kind, float(radius), yaw_ned_to_enu_deg(item.param4)))
    return plan


def _item_position(item: MissionItemInt, origin: GeoOrigin | None, home_z: float, previous: np.ndarray) -> np.ndarray:
    if item.frame == M.MAV_FRAME_LOCAL_NED:
        return ned_to_enu([item.x / LOCAL_SCALE, item.y / LOCAL_SCALE, item.z])
    if item.frame not in GLOBAL_ABSOLUTE | GLOBAL_RELATIVE:
        raise ValueError(f"mission item {item.seq}: frame {item.frame} unsupported")
    if origin is None:
        raise ValueError(f"mission item {item.seq} is global: the vehicle's GPS_GLOBAL_ORIGIN is needed")
    z = home_z + item.z if item.frame in GLOBAL_RELATIVE else item.z - origin.alt_m
    if item.x == 0 and item.y == 0:
        return np.array([previous[0], previous[1], z])
    east, north, _ = origin.to_local(item.x / GLOBAL_SCALE, item.y / GLOBAL_SCALE, origin.alt_m)
    return np.array([east, north, z])


def pentagon_plan(circumradius: float = 2.0, height: float = 3.0) -> list[PlanWaypoint]:
    """The thesis's pentagon (section 2.6, as flightstack/mission.py's Pentagon): take-off at the room's centre
    to `height` (m), the five vertices at `height` around the centre, vertex 1 on +x (east) and the others
    counter-clockwise, vertex 1 again, then a landing below vertex 1."""
    vertices = [np.array([circumradius * math.cos(2.0 * math.pi * k / 5),
                          circumradius * math.sin(2.0 * math.pi * k / 5), height]) for k in range(5)]
    return ([PlanWaypoint([0.0, 0.0, height], "takeoff")]
            + [PlanWaypoint(v, "waypoint") for v in vertices + [vertices[0]]]
            + [PlanWaypoint([vertices[0][0], vertices[0][1], 0.0], "land")])
