"""External poses (VISION_POSITION_ESTIMATE, ATT_POS_MOCAP): the positioning service's input to the EKFs on
POS_SOURCE = 1, converted from NED / FRD to K_E and checked. A pose is refused when it is not finite, its
quaternion is not a unit one or it is more than geofence.EXTERNAL_POSE_SLACK outside the room: no positioning
system indoors can see there. Outliers inside the room are the estimator's innovation gate's."""

import math
from dataclasses import dataclass

import numpy as np

from flightstack import geofence
from frames.ned import euler_ned_to_enu, ned_to_enu, pose_covariance_enu_to_ned
from frames.rotations import euler_from_quat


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


def from_vision_position_estimate(msg, now_ns: int) -> ExternalPose | str:
    """The pose of a VISION_POSITION_ESTIMATE received at now_ns (simulated), or why it is refused."""
    roll, pitch, yaw = euler_ned_to_enu(msg.roll, msg.pitch, msg.yaw)
    return _checked(now_ns, ned_to_enu([msg.x, msg.y, msg.z]), (roll, pitch, yaw), msg.covariance)


def from_att_pos_mocap(msg, now_ns: int) -> ExternalPose | str:
    """The pose of an ATT_POS_MOCAP received at now_ns (simulated), or why it is refused."""
    q = np.array(msg.q, dtype=float)
    norm = float(np.linalg.norm(q))
    if not abs(norm - 1.0) < 0.1:  # NaN too
        return f"quaternion of norm {norm:.3g}"
    roll, pitch, yaw = euler_ned_to_enu(*euler_from_quat(q / norm))
    return _checked(now_ns, ned_to_enu([msg.x, msg.y, msg.z]), (roll, pitch, yaw), msg.covariance)


def _checked(now_ns: int, position, attitude, covariance) -> ExternalPose | str:
    position, attitude = np.asarray(position, float), np.asarray(attitude, float)
    why = geofence.outside_room(position, geofence.EXTERNAL_POSE_SLACK)
    if why is None and not (np.abs(attitude) <= 2 * math.pi).all():  # NaN too
        why = f"attitude {attitude} rad"
    if why:
        return why
    return ExternalPose(now_ns, position, attitude, pose_variance_from_mavlink(covariance))
