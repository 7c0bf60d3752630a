"""Waypoint switching of section 2.6: advance from waypoint i+1 to i+2 when the position condition
(2.92a) or (2.92b) holds together with the yaw condition (2.93).

Yaw angles are continuous (not wrapped into [0, 2 pi)), as the thesis requires for (2.93).
"""

import math


def position_condition(position, target, previous, radius: float, lam: float) -> bool:
    """(2.92a) ||xi_d^(i+1) - xi|| < radius  or  (2.92b) ||xi_d^(i+1) - xi|| < lam ||xi_d^(i+1) - xi_d^(i)||."""
    to_target = math.dist(position, target)
    if to_target < radius:
        return True
    return previous is not None and to_target < lam * math.dist(target, previous)


def yaw_condition(yaw: float, target_yaw: float, tolerance: float) -> bool:
    """(2.93) |Psi_d^(i+1) - Psi| < tolerance."""
    return abs(target_yaw - yaw) < tolerance


def may_advance(position, yaw, target, target_yaw, previous, radius, lam, yaw_tolerance) -> bool:
    return position_condition(position, target, previous, radius, lam) and yaw_condition(yaw, target_yaw, yaw_tolerance)
