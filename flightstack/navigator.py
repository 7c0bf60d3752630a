"""Mission progress: turns mission items into the step reference (position, yaw) that feeds the prefilter.

Take-off climbs straight up by MIS_TAKEOFF_ALT; waypoints advance by (2.92)-(2.93); landing lowers the reference
at LND_SPEED until it is below the floor, and reports `landed` once the estimate has stayed near the
take-off height, still, for LND_DETECT_T. A mission that ends without a landing holds its last waypoint.

The walk is compiled (`navigator_update` on a NAV row and the mission's ITEM rows), so that a fleet's navigators
run inside the fleet's step; `Navigator` is the handle on one row.
"""

import math
from enum import Enum

import numpy as np
from numba import njit

from flightstack.guidance.waypoints import advance_condition
from flightstack.mission import ItemKind, MissionItem
from packing.layout import Layout


class Phase(Enum):
    TAKEOFF = "takeoff"
    WAYPOINTS = "waypoints"
    HOLD = "hold"
    LANDING = "landing"
    LANDED = "landed"


PHASES = tuple(Phase)
_TAKEOFF, _WAYPOINTS, _HOLD, _LANDING, _LANDED = (float(PHASES.index(p)) for p in PHASES)
KINDS = tuple(ItemKind)
_KIND_TAKEOFF, _KIND_WAYPOINT = float(KINDS.index(ItemKind.TAKEOFF)), float(KINDS.index(ItemKind.WAYPOINT))
LANDED_HEIGHT = 0.05  # m above the take-off height counts as on the floor
LANDED_SPEED = 0.1  # m/s

#: One mission item: its kind (index in ItemKind), position (m, K_E; a take-off's z is its height above home),
#: yaw (rad), tag and acceptance radius (m; NaN: (2.92a) or (2.92b)).
ITEM = Layout([("kind", 1), ("position", 3), ("yaw", 1), ("tag", 1), ("radius", 1)], size=7)
_I_KIND, _I_X, _I_Y, _I_Z = ITEM.start("kind"), *range(ITEM.start("position"), ITEM.start("position") + 3)
_I_YAW, _I_TAG, _I_RADIUS = ITEM.start("yaw"), ITEM.start("tag"), ITEM.start("radius")
#: A navigator's state: phase (index in PHASES), item index, waypoints reached, items completed (their tags are
#: the `passed` ones), home (m, K_E), target (m, K_E) and its yaw (rad), the previous waypoint and whether there
#: is one, the time still near the floor (s), and where its items are: first row and count.
NAV = Layout([("phase", 1), ("index", 1), ("reached", 1), ("completed", 1), ("home", 3), ("target", 3),
              ("target_yaw", 1), ("previous", 3), ("has_previous", 1), ("still_for", 1), ("first", 1),
              ("count", 1)], size=18)
_PHASE, _INDEX, _REACHED, _COMPLETED = (NAV.start(n) for n in ("phase", "index", "reached", "completed"))
_HOME, _TARGET, _PREVIOUS = NAV["home"], NAV["target"], NAV["previous"]
_HOME_Z, _TARGET_X, _TARGET_Y, _TARGET_Z = NAV.start("home") + 2, *range(NAV.start("target"), NAV.start("target") + 3)
_TARGET_YAW, _HAS_PREVIOUS, _STILL_FOR = NAV.start("target_yaw"), NAV.start("has_previous"), NAV.start("still_for")
_FIRST, _COUNT = NAV.start("first"), NAV.start("count")


def pack_items(items: list[MissionItem]) -> np.ndarray:
    """The ITEM rows (len(items), ITEM.size) of a mission."""
    rows = np.empty((len(items), ITEM.size))
    for row, item in zip(rows, items):
        row[:] = ITEM.pack(kind=KINDS.index(item.kind), position=item.position, yaw=item.yaw, tag=item.tag,
                           radius=item.radius)
    return rows


@njit(cache=True)
def enter(nav, items, index, yaw):
    """Make item `index` the one flown to (the mission's end: HOLD), its target and yaw from `yaw` (rad)."""
    nav[_INDEX] = index
    if index >= nav[_COUNT]:
        nav[_PHASE] = _HOLD
        return
    item = items[int(nav[_FIRST]) + index]
    if item[_I_KIND] == _KIND_TAKEOFF:
        nav[_PHASE] = _TAKEOFF
        nav[_TARGET_Z] = nav[_HOME_Z] + item[_I_Z]
        nav[_TARGET_YAW] = yaw
    elif item[_I_KIND] == _KIND_WAYPOINT:
        nav[_PHASE] = _WAYPOINTS
        nav[_TARGET_X], nav[_TARGET_Y], nav[_TARGET_Z] = item[_I_X], item[_I_Y], item[_I_Z]
        nav[_TARGET_YAW] = item[_I_YAW]
    else:
        nav[_PHASE] = _LANDING
        nav[_TARGET_X], nav[_TARGET_Y] = item[_I_X], item[_I_Y]
        nav[_TARGET_YAW] = yaw


@njit(cache=True)
def _move_on(nav, items):
    """The item flown to is done: remembered as the previous one, completed, the next one entered."""
    nav[_PREVIOUS] = nav[_TARGET]
    nav[_HAS_PREVIOUS] = 1.0
    nav[_COMPLETED] += 1.0
    enter(nav, items, int(nav[_INDEX]) + 1, nav[_TARGET_YAW])


@njit(cache=True)
def navigator_update(nav, items, position, yaw, velocity, dt, radius, lam, yaw_tol, land_speed, landed_time):
    """One control step of the walk on the NAV row `nav` (in place): estimated position (m, K_E), yaw (rad),
    velocity (m/s, K_E); WPT_RADIUS (m), WPT_LAMBDA, WPT_YAW_TOL (rad), LND_SPEED (m/s), LND_DETECT_T (s)."""
    phase = nav[_PHASE]
    if phase == _LANDED or phase == _HOLD:
        return
    target = nav[_TARGET]
    if phase == _LANDING:
        floor = nav[_HOME_Z] - 0.2
        lowered = nav[_TARGET_Z] - land_speed * dt
        nav[_TARGET_Z] = lowered if lowered > floor else floor
        near = position[2] < nav[_HOME_Z] + LANDED_HEIGHT and abs(velocity[2]) < LANDED_SPEED
        nav[_STILL_FOR] = nav[_STILL_FOR] + dt if near and nav[_TARGET_Z] <= floor else 0.0
        if nav[_STILL_FOR] >= landed_time:
            nav[_PHASE] = _LANDED
            nav[_COMPLETED] += 1.0
        return
    index = int(nav[_INDEX])
    item = items[int(nav[_FIRST]) + index]
    previous, target_yaw = nav[_PREVIOUS], nav[_TARGET_YAW]
    if item[_I_KIND] == _KIND_TAKEOFF:
        if advance_condition(position, yaw, target, target_yaw, previous, False, radius, lam, yaw_tol):
            _move_on(nav, items)
        return
    if math.isfinite(item[_I_RADIUS]):  # a waypoint that must be visited: (2.92a) with its own radius only
        radius, lam = item[_I_RADIUS], 0.0
    if advance_condition(position, yaw, target, target_yaw, previous, nav[_HAS_PREVIOUS] == 1.0, radius, lam,
                         yaw_tol):
        is_last = index + 1 >= nav[_COUNT] or items[int(nav[_FIRST]) + index + 1, _I_KIND] != _KIND_WAYPOINT
        if is_last and not advance_condition(position, yaw, target, target_yaw, previous, False, radius, 0.0,
                                             yaw_tol):
            return  # the last waypoint is reached by (2.92a) only: there is nothing to move on to
        nav[_REACHED] += 1.0
        _move_on(nav, items)


class Navigator:
    """The walk through one mission: a handle on a NAV row (its own, or a fleet's) and the mission's items."""

    def __init__(self, items: list[MissionItem], home: np.ndarray, home_yaw: float, start: np.ndarray | None = None,
                 row: np.ndarray | None = None, pool: np.ndarray | None = None, first: int = 0):
        """home: estimated take-off position (on the floor); start: where the reference is now (default home).
        row, pool, first: a fleet's NAV row and its item pool, the mission's rows at pool[first:] (already
        written); default: this navigator's own."""
        self.items = items
        self.row = np.zeros(NAV.size) if row is None else row
        self.pool = pack_items(items) if pool is None else pool  # the ITEM rows its NAV row points into
        self._drained = 0  # completed items whose tags `passed` no longer lists
        nav = self.row
        nav[:] = 0.0
        nav[_HOME] = home
        nav[_TARGET] = nav[_HOME] if start is None else start
        nav[_TARGET_YAW] = home_yaw
        nav[_FIRST], nav[_COUNT] = first, len(items)
        enter(nav, self.pool, 0, float(home_yaw))
        self.waypoint_total = sum(1 for i in items if i.kind is ItemKind.WAYPOINT)

    @property
    def phase(self) -> Phase:
        return PHASES[int(self.row[_PHASE])]

    @property
    def index(self) -> int:
        return int(self.row[_INDEX])

    @property
    def reached(self) -> int:
        """Waypoints whose switching condition has held."""
        return int(self.row[_REACHED])

    @property
    def home(self) -> np.ndarray:
        return self.row[_HOME].copy()

    @property
    def target(self) -> np.ndarray:
        """The step reference (m, K_E), a copy; assigning it moves the reference (offboard)."""
        return self.row[_TARGET].copy()

    @target.setter
    def target(self, value) -> None:
        self.row[_TARGET] = value

    @property
    def target_yaw(self) -> float:
        return float(self.row[_TARGET_YAW])

    @target_yaw.setter
    def target_yaw(self, value: float) -> None:
        self.row[_TARGET_YAW] = value

    @property
    def passed(self) -> "PassedTags":
        """Tags (>= 0) of the items completed since the owner last emptied this list (`passed.clear()`)."""
        return PassedTags(self)

    def active_waypoint(self) -> int:
        """Index among WAYPOINT items of the one being flown to, or -1."""
        index = self.index
        if index >= len(self.items) or self.items[index].kind is not ItemKind.WAYPOINT:
            return -1
        return sum(1 for i in self.items[:index] if i.kind is ItemKind.WAYPOINT)

    def update(self, position, yaw: float, velocity, dt: float, radius: float, lam: float, yaw_tol: float,
               land_speed: float, landed_time: float) -> None:
        """One step of the walk (a fleet's step runs navigator_update on its rows itself)."""
        navigator_update(self.row, self.pool, np.asarray(position, float), float(yaw), np.asarray(velocity, float),
                         dt, radius, lam, yaw_tol, land_speed, landed_time)


class PassedTags(list):
    """A navigator's passed tags (a list snapshot); clear() also empties them at the navigator."""

    def __init__(self, navigator: Navigator):
        completed = int(navigator.row[_COMPLETED])
        super().__init__(t for t in (item.tag for item in navigator.items[navigator._drained:completed]) if t >= 0)
        self._navigator, self._completed = navigator, completed

    def clear(self) -> None:
        super().clear()
        self._navigator._drained = self._completed
