"""Mission progress: turns mission items into the step reference (position, yaw) that feeds the prefilter.

Take-off climbs straight up by MIS_TAKEOFF_ALT; waypoints advance by (2.92)-(2.93); landing lowers the reference
at LND_SPEED until it is below the floor, and reports `landed` once the estimate has stayed near the
take-off height, still, for LND_DETECT_T. A mission that ends without a landing holds its last waypoint.
"""

import math
from enum import Enum

import numpy as np

from flightstack.guidance.waypoints import may_advance
from flightstack.mission import ItemKind, MissionItem


class Phase(Enum):
    TAKEOFF = "takeoff"
    WAYPOINTS = "waypoints"
    HOLD = "hold"
    LANDING = "landing"
    LANDED = "landed"


class Navigator:
    """Stateful walk through a mission; `update` is called once per control step."""

    LANDED_HEIGHT = 0.05  # m above the take-off height counts as on the floor
    LANDED_SPEED = 0.1  # m/s

    def __init__(self, items: list[MissionItem], home: np.ndarray, home_yaw: float, start: np.ndarray | None = None):
        """home: estimated take-off position (on the floor); start: where the reference is now (default home)."""
        self.items = items
        self.home = np.asarray(home, dtype=float).copy()
        self.index = 0
        self.reached = 0  # waypoints whose switching condition has held
        self.passed: list[int] = []  # tags of items completed since the owner last emptied this list
        self.phase = Phase.TAKEOFF
        self.target = (self.home if start is None else np.asarray(start, dtype=float)).copy()
        self.target_yaw = home_yaw
        self._previous: np.ndarray | None = None
        self._still_for = 0.0
        self._enter(0, home_yaw)

    @property
    def waypoint_total(self) -> int:
        return sum(1 for i in self.items if i.kind is ItemKind.WAYPOINT)

    def active_waypoint(self) -> int:
        """Index among WAYPOINT items of the one being flown to, or -1."""
        if self.index >= len(self.items) or self.items[self.index].kind is not ItemKind.WAYPOINT:
            return -1
        return sum(1 for i in self.items[: self.index] if i.kind is ItemKind.WAYPOINT)

    def _enter(self, index: int, yaw: float) -> None:
        self.index = index
        if index >= len(self.items):
            self.phase = Phase.HOLD
            return
        item = self.items[index]
        if item.kind is ItemKind.TAKEOFF:
            self.phase = Phase.TAKEOFF
            self.target = np.array([self.target[0], self.target[1], self.home[2] + item.position[2]])
            self.target_yaw = yaw
        elif item.kind is ItemKind.WAYPOINT:
            self.phase = Phase.WAYPOINTS
            self.target = np.array(item.position)
            self.target_yaw = item.yaw
        else:
            self.phase = Phase.LANDING
            self.target = np.array([item.position[0], item.position[1], self.target[2]])
            self.target_yaw = yaw

    def update(self, position, yaw: float, velocity, dt: float, radius: float, lam: float, yaw_tol: float,
               land_speed: float, landed_time: float) -> None:
        if self.phase in (Phase.LANDED, Phase.HOLD):
            return
        if self.phase is Phase.LANDING:
            floor = self.home[2] - 0.2
            self.target[2] = max(floor, self.target[2] - land_speed * dt)
            near = position[2] < self.home[2] + self.LANDED_HEIGHT and abs(velocity[2]) < self.LANDED_SPEED
            self._still_for = self._still_for + dt if near and self.target[2] <= floor else 0.0
            if self._still_for >= landed_time:
                self.phase = Phase.LANDED
                self._complete()
            return
        item = self.items[self.index]
        if item.kind is ItemKind.TAKEOFF:
            if may_advance(position, yaw, self.target, self.target_yaw, None, radius, lam, yaw_tol):
                self._previous = self.target.copy()
                self._complete()
                self._enter(self.index + 1, self.target_yaw)
            return
        if math.isfinite(item.radius):  # a waypoint that must be visited: (2.92a) with its own radius only
            radius, lam = item.radius, 0.0
        if may_advance(position, yaw, self.target, self.target_yaw, self._previous, radius, lam, yaw_tol):
            is_last = self.index + 1 >= len(self.items) or self.items[self.index + 1].kind is not ItemKind.WAYPOINT
            if is_last and not may_advance(position, yaw, self.target, self.target_yaw, None, radius, 0.0, yaw_tol):
                return  # the last waypoint is reached by (2.92a) only: there is nothing to move on to
            self.reached += 1
            self._previous = self.target.copy()
            self._complete()
            self._enter(self.index + 1, self.target_yaw)

    def _complete(self) -> None:
        tag = self.items[self.index].tag if self.index < len(self.items) else -1
        if tag >= 0:
            self.passed.append(tag)
