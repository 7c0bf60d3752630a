"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED and LOCAL_OFFSET_NED) converted to K_E
for the commander, which checks them against the geofence and the speed limit."""

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as M

from frames.ned import euler_ned_to_enu, ned_to_enu

FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED)
POSITION_IGNORED, VELOCITY_IGNORED = 0b111, 0b111000  # type_mask bits


@dataclass(frozen=True)
class Setpoint:
    position: np.ndarray | None  # m, K_E; None: not set
    velocity: np.ndarray | None  # m/s, K_E; None: not set
    yaw: float | None  # rad, ENU; None: keep the yaw


def setpoint_from_mavlink(msg, reference_position) -> Setpoint | str:
    """The setpoint of a SET_POSITION_TARGET_LOCAL_NED in one of FRAMES (a LOCAL_OFFSET_NED position counts
    from `reference_position`, m, K_E), or why it is refused: a yaw beyond +-2 pi rad (NaN keeps the yaw)."""
    mask = msg.type_mask
    ignore_pos = mask & POSITION_IGNORED == POSITION_IGNORED
    ignore_vel = mask & VELOCITY_IGNORED == VELOCITY_IGNORED
    ignore_yaw = bool(mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
    position = velocity = None
    if not ignore_pos:
        position = ned_to_enu([msg.x, msg.y, msg.z])
        if msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
            position = ned_to_enu([msg.x, msg.y, msg.z]) + reference_position
    if not ignore_vel:
        velocity = ned_to_enu([msg.vx, msg.vy, msg.vz])
    yaw = None
    if not ignore_yaw and not math.isnan(msg.yaw):
        if not abs(msg.yaw) <= 2 * math.pi:
            return f"yaw {msg.yaw} rad"
        yaw = euler_ned_to_enu(0.0, 0.0, msg.yaw)[2]
    return Setpoint(position, velocity, yaw)
