"""MAVLink mission items to the commander's K_E items: which stored items the vehicle accepts (MISSION_ACK
results), and what each means in K_E. Global frames take lat/lon in 1e-7 deg from the endpoint's GeoOrigin;
RELATIVE_ALT heights count from home (flightstack/mavlink/home.py); LOCAL_NED takes x, y in 1e-4 m
(MISSION_ITEM_INT's scaling) from K_E's origin."""

import math
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as M

from flightstack.commander import Commander
from flightstack.guidance.flight_plan import min_cruise_speed
from flightstack.mavlink.home import RELATIVE_ALT_FRAMES, home_height
from flightstack.mavlink.mission_protocol import StoredItem
from flightstack.mission import ItemKind, MissionItem
from frames.ned import GeoOrigin, euler_ned_to_enu, ned_to_enu

#: Item commands accepted; NAV_DELAY and the gimbal items are stored and not flown.
SUPPORTED_COMMANDS = {M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_DO_CHANGE_SPEED,
                      M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_DELAY, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                      M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE}
POSITION_COMMANDS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND)
POSITION_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                   M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_MISSION)


def parameter_error(item: StoredItem, slowest_speed: float) -> tuple[int, str]:
    """(MAV_MISSION_INVALID_PARAM*, why) for an item whose numbers its command cannot take (a DO_CHANGE_SPEED
    slower than `slowest_speed`, m/s, or infinite), else (MAV_MISSION_ACCEPTED, "")."""
    if item.command == M.MAV_CMD_DO_CHANGE_SPEED:
        speed = item.param2
        if math.isinf(speed) or 0 < speed < slowest_speed:
            return M.MAV_MISSION_INVALID_PARAM2, f"speed {speed:.3g} m/s, not in [{slowest_speed:.3f}, inf)"
        return M.MAV_MISSION_ACCEPTED, ""
    if item.command not in POSITION_COMMANDS:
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


def item_position(item: StoredItem, previous: np.ndarray, origin: GeoOrigin, home_z: float) -> np.ndarray:
    """The item's point in K_E (m); a global item at lat/lon 0/0 keeps the previous point's east and north,
    RELATIVE_ALT heights count from home_z (m, K_E)."""
    f = item.frame
    if f == M.MAV_FRAME_LOCAL_NED:
        return ned_to_enu([item.x / 1e4, item.y / 1e4, item.z])
    if item.x == 0 and item.y == 0:
        east_north = previous[:2]
    else:
        east_north = origin.to_local(item.x / 1e7, item.y / 1e7, origin.alt_m)[:2]
    z = home_z + item.z if f in RELATIVE_ALT_FRAMES else item.z - origin.alt_m
    return np.array([east_north[0], east_north[1], z])


class MissionItems:
    """The MissionProtocol's judge of uploaded items and the commander's source of K_E missions."""

    def __init__(self, commander: Commander, origin: GeoOrigin, statustext: Callable[[int, str], None]):
        self.commander = commander
        self.stack = commander.stack
        self.origin = origin
        self.statustext = statustext

    def result(self, item: StoredItem) -> int:
        """The MISSION_ACK result of one uploaded item, with a STATUSTEXT saying why when it is refused."""
        if item.command not in SUPPORTED_COMMANDS:
            self.statustext(M.MAV_SEVERITY_WARNING, f"mission refused: item {item.seq} has unsupported command {item.command}")
            return M.MAV_MISSION_UNSUPPORTED
        if item.command in POSITION_COMMANDS and item.frame not in POSITION_FRAMES:
            self.statustext(M.MAV_SEVERITY_WARNING, f"mission refused: item {item.seq} has unsupported frame {item.frame}")
            return M.MAV_MISSION_UNSUPPORTED_FRAME
        result, why = parameter_error(item, min_cruise_speed(self.stack.params))
        if result == M.MAV_MISSION_ACCEPTED:
            plan, _, _ = self.plan_items(item, self.here(), math.nan)
            why = self.commander.mission_violation(plan)
            result = M.MAV_MISSION_DENIED if why else M.MAV_MISSION_ACCEPTED
        if why:
            self.statustext(M.MAV_SEVERITY_WARNING, f"mission refused: item {item.seq}: {why}")
        return result

    def here(self) -> np.ndarray:
        """Where a mission starts (K_E, m): the reference in flight, else the estimate, else the origin."""
        if self.stack.navigator:
            return self.stack.prefilter.state[0, :3].copy()
        return self.stack.estimate.position if self.stack.estimate is not None else np.zeros(3)

    def plan_items(self, item: StoredItem, previous: np.ndarray, speed: float):
        """(the commander's items for `item`, the position after it, the cruise speed after it)."""
        if item.command == M.MAV_CMD_DO_CHANGE_SPEED and math.isfinite(item.param2) and item.param2 > 0:
            return [], previous, item.param2
        if item.command == M.MAV_CMD_NAV_WAYPOINT:
            pos = item_position(item, previous, self.origin, home_height(self.commander))
            yaw = math.nan if not math.isfinite(item.param4) else euler_ned_to_enu(0, 0, math.radians(item.param4))[2]
            radius = item.param2 if math.isfinite(item.param2) and item.param2 > 0 else self.stack.params["WPT_RADIUS"]
            return [MissionItem.waypoint(*pos, yaw, item.seq, speed, radius)], pos, speed
        if item.command == M.MAV_CMD_NAV_TAKEOFF:
            home_z = home_height(self.commander)
            h = item.z if item.frame in RELATIVE_ALT_FRAMES else (
                item_position(item, previous, self.origin, home_z)[2] - home_z)
            return [MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, h), math.nan, item.seq)], previous, speed
        if item.command == M.MAV_CMD_NAV_LAND:
            pos = item_position(item, previous, self.origin, home_height(self.commander))
            return [MissionItem(ItemKind.LAND, tuple(pos), math.nan, item.seq)], previous, speed
        if item.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH and self.commander.home is not None:
            h = self.commander.home
            return ([MissionItem.waypoint(h[0], h[1], previous[2], math.nan, -1),
                     MissionItem(ItemKind.LAND, tuple(h), math.nan, item.seq)], previous, speed)
        return [], previous, speed

    def stored(self, items: list[StoredItem]) -> None:
        """A mission stored (or cleared) by the MissionProtocol: its K_E items to the commander."""
        plan: list[MissionItem] = []
        previous, speed = self.here(), math.nan
        for item in items:
            converted, previous, speed = self.plan_items(item, previous, speed)
            plan += converted
        self.commander.set_mission(plan)
        self.statustext(M.MAV_SEVERITY_INFO, f"mission of {len(items)} items stored")

    def set_current(self, seq: int) -> None:
        """MISSION_SET_CURRENT: the commander's mission restarts at the first K_E item of item `seq`."""
        plan_index = next((k for k, it in enumerate(self.commander.mission) if it.tag >= seq), 0)
        self.commander.mission_start = plan_index
        self.commander.mission_finished = False
