"""The indoor geofence: the room's box (walls and ceiling moved in by GF_MARGIN, the floor as it is) and,
as PX4 names them, the largest horizontal and vertical distances from home (GF_MAX_HOR_DIST,
GF_MAX_VER_DIST; 0 = no limit). Pure checks on K_E points (m, z up, origin on the floor at the room's
centre); the commander refuses targets outside it and enforces it in flight (GF_ACTION).

The room is frames/room.py's, the one sim/, positioning/ and groundstation/scene.py use.
"""

import math
from dataclasses import dataclass

import numpy as np

from frames import room

#: Lowest target above the floor (m): below it a vehicle would sit on the floor, armed, in HOLD.
MIN_TARGET_HEIGHT = 0.2
#: Airborne when the estimate is this far above the floor (m); the vehicle stands at 0.08 m on it.
AIRBORNE_HEIGHT = 0.3

#: A breach holds this far (m) inside the fence, so that holding does not straddle its boundary.
BREACH_HOLD_INSET = 0.2
#: External poses more than this far outside the room (m) are refused: nothing indoors can see there.
EXTERNAL_POSE_SLACK = 1.0

# GF_ACTION, PX4's values
ACTION_NONE, ACTION_WARN, ACTION_HOLD, ACTION_RETURN, ACTION_TERMINATE, ACTION_LAND = range(6)


def outside_room(point, slack: float = 0.0) -> str | None:
    """Why `point` (K_E, m) is not a finite point within `slack` (m) of the room, or None."""
    p = np.asarray(point, dtype=float)
    if p.shape != (3,) or not np.isfinite(p).all():
        return "not a finite point"
    half = (room.SIZE_M[0] / 2, room.SIZE_M[1] / 2)
    if abs(p[0]) > half[0] + slack or abs(p[1]) > half[1] + slack or not -slack <= p[2] <= room.SIZE_M[2] + slack:
        return f"({p[0]:.3g}, {p[1]:.3g}, {p[2]:.3g}) m is more than {slack} m outside the room"
    return None


@dataclass(frozen=True)
class Geofence:
    low: np.ndarray  # (3,) m, K_E: the box's lowest corner
    high: np.ndarray  # (3,) m
    home: np.ndarray | None = None  # m, K_E; None: the distance limits do not apply yet
    max_horizontal: float = 0.0  # m from home; 0: no limit
    max_vertical: float = 0.0  # m above or below home; 0: no limit

    @staticmethod
    def from_params(params, home=None) -> "Geofence":
        m = params["GF_MARGIN"]
        half_x, half_y, height = room.SIZE_M[0] / 2, room.SIZE_M[1] / 2, room.SIZE_M[2]
        return Geofence(np.array([-half_x + m, -half_y + m, 0.0]), np.array([half_x - m, half_y - m, height - m]),
                        None if home is None else np.asarray(home, float), params["GF_MAX_HOR_DIST"],
                        params["GF_MAX_VER_DIST"])

    def violation(self, point) -> str | None:
        """Why `point` (K_E, m) is outside the fence, or None when it is inside."""
        p = np.asarray(point, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            return "not a finite point"
        for axis, name in enumerate("xyz"):
            if not self.low[axis] <= p[axis] <= self.high[axis]:
                return (f"{name} = {p[axis]:.2f} m outside the room's fence [{self.low[axis]:.2f}, "
                        f"{self.high[axis]:.2f}]")
        if self.home is not None:
            horizontal = math.hypot(p[0] - self.home[0], p[1] - self.home[1])
            if self.max_horizontal > 0 and horizontal > self.max_horizontal:
                return f"{horizontal:.2f} m from home, beyond GF_MAX_HOR_DIST {self.max_horizontal:.2f} m"
            vertical = abs(p[2] - self.home[2])
            if self.max_vertical > 0 and vertical > self.max_vertical:
                return f"{vertical:.2f} m above or below home, beyond GF_MAX_VER_DIST {self.max_vertical:.2f} m"
        return None

    def target_violation(self, point) -> str | None:
        """As `violation`, for a point to fly to: also refused below MIN_TARGET_HEIGHT above the floor."""
        why = self.violation(point)
        if why is None and float(point[2]) < self.low[2] + MIN_TARGET_HEIGHT:
            return f"z = {float(point[2]):.2f} m below the lowest target height {MIN_TARGET_HEIGHT} m"
        return why

    def clamp_target(self, point, inset: float = 0.0) -> np.ndarray:
        """The target nearest to `point` that `target_violation` accepts: inside the box (by `inset`, m, from
        its walls and ceiling), at least MIN_TARGET_HEIGHT above the floor, pulled toward home within the
        distance limits."""
        p = np.clip(np.asarray(point, dtype=float), self.low + (inset, inset, MIN_TARGET_HEIGHT), self.high - inset)
        if self.home is not None:
            if self.max_horizontal > 0:
                d = p[:2] - self.home[:2]
                r = float(np.hypot(*d))
                if r > self.max_horizontal:
                    p[:2] = self.home[:2] + d * (self.max_horizontal / r)
            if self.max_vertical > 0:
                p[2] = np.clip(p[2], self.home[2] - self.max_vertical, self.home[2] + self.max_vertical)
        return p
