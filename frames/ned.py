"""The one conversion between quadstack's frames and MAVLink's.

quadstack's world frame K_E is ENU: +x east, +y NORTH, +z up, origin on the floor at the room's centre.
Its body frame K_h is FLU: +x forward (towards motor 1), +y left, +z up.
MAVLink uses local NED (+x north, +y east, +z down) and FRD bodies (+x forward, +y right, +z down).
Global positions derive from a fixed indoor origin (`GeoOrigin`): the room's centre at floor level.

Only the MAVLink edges (flightstack/mavlink, groundstation/link) call these functions.
"""

import math
from typing import NamedTuple

import numpy as np

from frames.rotations import euler_from_quat, quat_from_euler, rot_body_to_world

# v_ned = ENU_TO_NED @ v_enu (its own inverse); v_frd = FLU_TO_FRD @ v_flu (its own inverse).
ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])

WGS84_A = 6378137.0  # m, equatorial radius
WGS84_E2 = 6.69437999014e-3  # first eccentricity squared


def enu_to_ned(v) -> np.ndarray:
    """A position, velocity or acceleration in K_E (ENU) as local NED."""
    v = np.asarray(v, dtype=float)
    return np.array([v[1], v[0], -v[2]])


ned_to_enu = enu_to_ned  # the swap is an involution


def flu_to_frd(v) -> np.ndarray:
    """A body vector (e.g. angular rate) in FLU as FRD."""
    v = np.asarray(v, dtype=float)
    return np.array([v[0], -v[1], -v[2]])


frd_to_flu = flu_to_frd


def euler_enu_to_ned(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """RPY of the body in K_E (FLU in ENU, (2.1)) as MAVLink RPY (FRD in NED). Yaw in NED is measured
    clockwise from north, ENU yaw counter-clockwise from east: yaw_ned = pi/2 - yaw_enu (wrapped)."""
    yaw_ned = math.pi / 2.0 - yaw
    return roll, -pitch, (yaw_ned + math.pi) % (2.0 * math.pi) - math.pi


def euler_ned_to_enu(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """Inverse of euler_enu_to_ned (yaw wrapped into [-pi, pi))."""
    yaw_enu = math.pi / 2.0 - yaw
    return roll, -pitch, (yaw_enu + math.pi) % (2.0 * math.pi) - math.pi


def quat_enu_to_ned(q_enu_flu) -> np.ndarray:
    """Quaternion (w, x, y, z) of FLU-in-ENU as FRD-in-NED."""
    return quat_from_euler(*euler_enu_to_ned(*euler_from_quat(np.asarray(q_enu_flu, dtype=float))))


def quat_ned_to_enu(q_ned_frd) -> np.ndarray:
    return quat_from_euler(*euler_ned_to_enu(*euler_from_quat(np.asarray(q_ned_frd, dtype=float))))


def pose_covariance_enu_to_ned(cov) -> np.ndarray:
    """A (6, 6) covariance of (x, y, z, roll, pitch, yaw) in K_E (ENU, m; angles of (2.1), rad) as MAVLink's
    (north, east, down, roll, pitch, yaw of FRD in NED): enu_to_ned and euler_enu_to_ned are linear in each
    component (roll, -pitch, pi/2 - yaw), so the map is exact. Its own inverse."""
    C = np.zeros((6, 6))
    C[:3, :3] = ENU_TO_NED
    C[3:, 3:] = np.diag([1.0, -1.0, -1.0])
    return C @ np.asarray(cov, dtype=float) @ C.T


def rotation_ned_frd(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R (FRD body to NED) of an ENU/FLU attitude, built from the frame swaps: a check on the formulas."""
    return ENU_TO_NED @ rot_body_to_world(roll, pitch, yaw) @ FLU_TO_FRD


class GeoOrigin(NamedTuple):
    """WGS84 position of K_E's origin (floor, room centre). Default: BME campus, Budapest, where the
    thesis's vehicle flew (47.4725 N, 19.0596 E, 105 m above mean sea level)."""

    lat_deg: float = 47.4725
    lon_deg: float = 19.0596
    alt_m: float = 105.0

    def _radii(self) -> tuple[float, float]:
        """(meridian, prime vertical) radii of curvature at the origin, m."""
        s = math.sin(math.radians(self.lat_deg))
        w = math.sqrt(1.0 - WGS84_E2 * s * s)
        return WGS84_A * (1.0 - WGS84_E2) / w**3, WGS84_A / w

    def to_global(self, enu) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m AMSL) of a K_E point; tangent-plane approximation (error < 1 mm in a
        room: it grows with the square of the distance, 1e-6 m at 10 m)."""
        r_m, r_n = self._radii()
        lat = self.lat_deg + math.degrees(enu[1] / r_m)
        lon = self.lon_deg + math.degrees(enu[0] / (r_n * math.cos(math.radians(self.lat_deg))))
        return lat, lon, self.alt_m + enu[2]

    def to_local(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        """K_E point (ENU, m) of a WGS84 position; inverse of to_global."""
        r_m, r_n = self._radii()
        north = math.radians(lat_deg - self.lat_deg) * r_m
        east = math.radians(lon_deg - self.lon_deg) * r_n * math.cos(math.radians(self.lat_deg))
        return np.array([east, north, alt_m - self.alt_m])
