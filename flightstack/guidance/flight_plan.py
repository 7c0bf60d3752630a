"""Mission items (K_E) to the navigator's items: each leg split into waypoints a spacing apart, so that the
thesis's stepping (2.92) with lambda = 3/4 keeps the motion continuous at a speed set by the spacing. Pure
functions, no I/O.
"""

import math

import numpy as np

from flightstack.mission import ItemKind, MissionItem, unwrap_toward

#: Cruise speed per waypoint spacing of the (2.92) stepping with lambda = 3/4 and T_f = 0.5 s, measured on a
#: 4 m leg: 0.86 1/s for spacings of 0.2-0.8 m; above 0.7 m/s the position loop saturates (0.76 m/s at 1.2 m).
SPEED_PER_SPACING = 0.86
MAX_CRUISE_SPEED = 0.7  # m/s
#: A guard on the leg planner: no leg inside the room needs more waypoints (9.4 m at 0.05 m spacing is 188).
MAX_LEG_WAYPOINTS = 1000


def min_cruise_speed(params) -> float:
    """Slowest cruise speed (m/s): the smallest NAV_WP_SPACING times SPEED_PER_SPACING."""
    return params.declaration("NAV_WP_SPACING").min * SPEED_PER_SPACING


def leg_spacing(spacing: float, slowest_speed: float, speed: float = math.nan) -> float:
    """Waypoint spacing (m) of a leg: `spacing` (NAV_WP_SPACING), or for a leg with a speed (m/s) that speed,
    held in [slowest_speed, MAX_CRUISE_SPEED], divided by SPEED_PER_SPACING."""
    if math.isfinite(speed) and speed > 0:
        return min(max(speed, slowest_speed), MAX_CRUISE_SPEED) / SPEED_PER_SPACING
    return spacing


def leg(start, end, yaw: float, spacing: float, tag: int = -1, radius: float = math.nan) -> list[MissionItem]:
    """Waypoints from start to end (m, K_E) at most `spacing` (m) apart, all facing `yaw` (rad); the last one,
    at end, carries `tag` and the acceptance `radius` (m). A leg of more than MAX_LEG_WAYPOINTS raises
    ValueError: its targets were not checked against the geofence."""
    distance = float(np.linalg.norm(end - start))
    if not distance / spacing <= MAX_LEG_WAYPOINTS:
        raise ValueError(f"a leg of {distance} m: targets must have been checked against the geofence")
    n = max(1, math.ceil(distance / spacing))
    items = [MissionItem.waypoint(*(start + (end - start) * k / n), yaw) for k in range(1, n)]
    items.append(MissionItem.waypoint(*end, yaw, tag, radius=radius))
    return items


def takeoff_from_floor(mission: list[MissionItem], position, yaw: float, home_height: float,
                       default_height: float) -> tuple[MissionItem, np.ndarray]:
    """The TAKEOFF a plan starts with on the floor, facing `yaw` (rad): to the height (m above home) of the
    mission's first item when it is a take-off, else `default_height`; and the point (K_E) above `position`
    it climbs to."""
    takeoff = mission[0] if mission and mission[0].kind is ItemKind.TAKEOFF else None
    h = takeoff.position[2] if takeoff else default_height
    item = MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, h), yaw, takeoff.tag if takeoff else -1)
    return item, np.array([position[0], position[1], home_height + h])


def flight_plan(mission: list[MissionItem], start: np.ndarray, yaw: float, spacing: float,
                slowest_speed: float) -> list[MissionItem]:
    """The navigator's items that fly `mission` (K_E) from `start` (m, K_E) facing `yaw` (rad): take-offs are
    skipped (a plan from the floor starts with `takeoff_from_floor`), each leg is split into waypoints
    (`leg_spacing` of NAV_WP_SPACING `spacing`, m), a waypoint that leaves the yaw free (NaN) gets a turn on
    the spot to face its leg first, and a LAND ends the plan where the vehicle is flying at its height."""
    out: list[MissionItem] = []
    ref = start
    for item in mission:
        if item.kind is ItemKind.TAKEOFF:
            continue
        if item.kind is ItemKind.LAND:
            target = np.array(item.position, dtype=float)
            target[2] = ref[2]
            out += leg(ref, target, yaw, spacing)
            out.append(MissionItem(ItemKind.LAND, tuple(target), yaw, item.tag))
            break
        end = np.array(item.position, dtype=float)
        heading = yaw
        if float(np.linalg.norm((end - ref)[:2])) > 0.05:
            heading = unwrap_toward(math.atan2(end[1] - ref[1], end[0] - ref[0]), yaw)
        item_spacing = leg_spacing(spacing, slowest_speed, item.speed)
        if math.isnan(item.yaw):
            out.append(MissionItem.waypoint(*ref, heading))  # face the leg, then fly it
            out += leg(ref, end, heading, item_spacing, item.tag, item.radius)
            yaw = heading
        else:
            yaw = unwrap_toward(item.yaw, yaw)
            out += leg(ref, end, yaw, item_spacing, item.tag, item.radius)
        ref = end
    return out
