"""The commander: flight modes, arming and its pre-arm checks, and the failsafes. Pure logic on
simulation time (integer ns), so that a sped-up or paused simulation does not trip a timeout.

Every request returns a `Verdict` (accepted, reason) that the MAVLink layer turns into a COMMAND_ACK and,
for refusals, a STATUSTEXT. Events (mode changes, failsafes) are queued as `Notice`s for STATUSTEXT.

Modes: HOLD (stay where the reference is), TAKEOFF (climb, then HOLD), MISSION, LAND (then disarm),
RTL (back over home at the present height, then LAND), OFFBOARD (external position/velocity setpoints;
back to HOLD when they stop).

Every target it is given (take-off, reposition, mission, offboard setpoint) must be finite and inside the
geofence (flightstack.geofence), or it is refused with the reason; in flight a breach of the fence is met
per GF_ACTION.
"""

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from pymavlink.dialects.v20 import common as M

from flightstack import geofence
from flightstack.geofence import Geofence
from flightstack.guidance.flight_plan import flight_plan, leg, min_cruise_speed, takeoff_from_floor
from flightstack.mission import ItemKind, MissionItem, unwrap_toward
from flightstack.navigator import Phase
from flightstack.onboard import FlightStack
from frames.constants import NS


class Mode(Enum):
    HOLD = "HOLD"
    TAKEOFF = "TAKEOFF"
    MISSION = "MISSION"
    LAND = "LAND"
    RTL = "RTL"
    OFFBOARD = "OFFBOARD"


class LandedState(Enum):
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True)
class Verdict:
    accepted: bool
    reason: str = ""


@dataclass(frozen=True)
class Notice:
    severity: int  # MAV_SEVERITY: 2 critical, 4 warning, 6 info
    text: str


def airborne(stack: FlightStack) -> bool:
    """Whether the estimate puts the vehicle off the floor (more than AIRBORNE_HEIGHT above it), whatever
    the navigator thinks: a vehicle in the air is never landed."""
    est = stack.estimate
    return est is not None and float(est.position[2]) > geofence.AIRBORNE_HEIGHT


def landed_state(stack: FlightStack) -> LandedState:
    """On the ground, taking off, in the air or landing, from the flight stack's navigator and, when it has
    no flight (disarmed, idling, landed), from the estimate's height."""
    nav = stack.navigator
    if not stack.armed or nav is None or nav.phase is Phase.LANDED:
        return LandedState.IN_AIR if airborne(stack) else LandedState.ON_GROUND
    if nav.phase is Phase.TAKEOFF:
        return LandedState.TAKEOFF
    if nav.phase is Phase.LANDING:
        return LandedState.LANDING
    return LandedState.IN_AIR


ACCEPTED = Verdict(True)
#: Fastest offboard velocity setpoint accepted (m/s): the position loop saturates at about 0.76 m/s, and a
#: faster target would run into the fence before the vehicle could follow it.
MAX_OFFBOARD_SPEED = 2.0
REFUSAL_NOTICE_NS = NS  # repeated refusals of streamed inputs are noticed at most once a second


class Commander:
    """Owns the mode and arming state of one vehicle's FlightStack."""

    def __init__(self, stack: FlightStack):
        self.stack = stack
        self.mode = Mode.HOLD
        self.mission: list[MissionItem] = []  # current mission, in K_E, tags = MAVLink sequence numbers
        self.mission_start = 0  # first mission item to fly
        self.mission_finished = False  # the mission's last item has been flown
        self.notices: list[Notice] = []
        self.reached: list[int] = []  # mission sequence numbers completed since last emptied
        self.home: np.ndarray | None = None
        self.failsafe: str | None = None
        self._last_gcs_ns: int | None = None
        self._last_pose_ns: int | None = None
        self._offboard_ns: int | None = None
        self._offboard_position: np.ndarray | None = None
        self._offboard_velocity = np.zeros(3)
        self._offboard_yaw: float | None = None
        self._battery_filtered: float | None = None  # V, 1 s low-pass for the failsafe
        self._was_armed = False
        self._hold_since_link_loss_ns: int | None = None
        self._fence_breached = False
        self._refusal_noticed_ns: dict[str, int] = {}
        self._fence: tuple[int, np.ndarray | None, Geofence | None] = (-1, None, None)  # (params version, home, fence)
        self.now_ns = 0

    # ----- state the MAVLink layer reports -----
    @property
    def armed(self) -> bool:
        return self.stack.armed

    @property
    def landed_state(self) -> LandedState:
        return landed_state(self.stack)

    def _param(self, name: str) -> float:
        return self.stack.params[name]

    def _notify(self, severity: int, text: str) -> None:
        self.notices.append(Notice(severity, text))

    def refusal_notice(self, kind: str, text: str) -> None:
        """A warning for a refused input that streams (setpoints, poses): at most one per kind a second."""
        last = self._refusal_noticed_ns.get(kind)
        if last is None or self.now_ns - last >= REFUSAL_NOTICE_NS:
            self._refusal_noticed_ns[kind] = self.now_ns
            self._notify(M.MAV_SEVERITY_WARNING, text)

    def fence(self, home=None) -> Geofence:
        """The geofence now; its distance limits count from `home` (default: the home of this flight, whose fence
        is built again only when a parameter or home changes: every step checks it)."""
        if home is not None:
            return Geofence.from_params(self.stack.params, home)
        version, cached_home, fence = self._fence
        if version != self.stack.params.version or cached_home is not self.home:
            fence = Geofence.from_params(self.stack.params, self.home)
            self._fence = (self.stack.params.version, self.home, fence)
        return fence

    def _set_mode(self, mode: Mode) -> None:
        if mode is not self.mode:
            self.mode = mode
            self._notify(M.MAV_SEVERITY_INFO, f"mode {mode.value}")

    # ----- inputs -----
    def gcs_heartbeat(self, now_ns: int) -> None:
        self._last_gcs_ns = now_ns

    def pose_received(self, now_ns: int) -> None:
        self._last_pose_ns = now_ns

    # ----- pre-arm checks -----
    def prearm_failure(self) -> str | None:
        """Why arming is refused now, or None."""
        est, st = self.stack.estimate, self.stack.estimator.state
        if est is None or st is None:
            return "estimator not running: no positioning received"
        if airborne(self.stack):
            return f"in the air ({float(est.position[2]):.2f} m above the floor)"
        refusal = self.stack.arming_refusal()
        if refusal:
            return refusal
        if self.pose_age_s() > self._param("FS_POS_TIMEOUT"):
            return "positioning lost"
        pos_std = float(np.sqrt(np.max(np.diag(st.p2)[6:9])))
        att_std = float(np.sqrt(np.max(np.diag(st.p1)[0:3])))
        bias_std = float(np.sqrt(np.max(np.diag(st.p1)[3:6])))
        if (pos_std > self._param("ARM_POS_STD") or att_std > self._param("ARM_ATT_STD")
                or bias_std > self._param("ARM_GB_STD")):
            return (f"estimator not converged (position std {pos_std:.3f} m, attitude std "
                    f"{math.degrees(att_std):.2f} deg, gyro bias std {math.degrees(bias_std):.3f} deg/s)")
        b = self.stack.battery_voltage
        if b is not None and b < self._param("BAT_LOW_V"):
            return f"battery low ({b:.2f} V)"
        return None

    def pose_age_s(self) -> float:
        """Simulated seconds since the flight stack last received a positioning sample; inf before the first."""
        return math.inf if self._last_pose_ns is None else (self.now_ns - self._last_pose_ns) / NS

    # ----- requests -----
    def arm(self) -> Verdict:
        if self.armed:
            return ACCEPTED
        why = self.prearm_failure()
        if why:
            return Verdict(False, why)
        est = self.stack.estimate
        self.home = est.position.copy()
        self.stack.arm()  # idling on the floor until a take-off or a mission
        self.failsafe = None
        self._set_mode(Mode.HOLD)
        self._notify(M.MAV_SEVERITY_INFO, "armed")
        return ACCEPTED

    def disarm(self, force: bool = False) -> Verdict:
        if not self.armed:
            return ACCEPTED
        if self.landed_state is not LandedState.ON_GROUND and not force:
            return Verdict(False, "in the air")
        self.stack.disarm()
        self._notify(M.MAV_SEVERITY_INFO, "disarmed")
        return ACCEPTED

    def takeoff(self, height: float | None = None) -> Verdict:
        """Climb by `height` (m above home; default MIS_TAKEOFF_ALT), then HOLD."""
        h = self._param("MIS_TAKEOFF_ALT") if height is None else height
        if not 0.2 <= h <= self._param("NAV_MAX_ALT"):  # NaN and inf too
            return Verdict(False, f"take-off height {h:.2f} m outside [0.2, {self._param('NAV_MAX_ALT')}]")
        est = self.stack.estimate
        if est is not None:
            base = self.home if self.armed and self.home is not None else est.position
            why = self.fence(base).target_violation((est.position[0], est.position[1], base[2] + h))
            if why:
                return Verdict(False, f"take-off to {why}")
        if not self.armed:
            v = self.arm()
            if not v.accepted:
                return v
        self.stack.start_mission([MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, h), 0.0)], home=self.home)
        self._set_mode(Mode.TAKEOFF)
        return ACCEPTED

    def land(self) -> Verdict:
        if not self.armed or self.landed_state is LandedState.ON_GROUND:
            return Verdict(False, "not flying")
        here = self.stack.prefilter.state[0, :3]
        self.stack.start_mission([MissionItem(ItemKind.LAND, tuple(here), 0.0)])
        self._set_mode(Mode.LAND)
        return ACCEPTED

    def hold(self) -> Verdict:
        if self.armed and self.landed_state is not LandedState.ON_GROUND:
            self.stack.start_mission([])
        self._set_mode(Mode.HOLD)
        return ACCEPTED

    def return_to_launch(self) -> Verdict:
        if not self.armed or self.home is None or self.landed_state is LandedState.ON_GROUND:
            return Verdict(False, "not flying")
        ref = self.stack.prefilter.state[0, :3]
        yaw = float(self.stack.prefilter.state[0, 3])
        height = max(ref[2], self.home[2] + self._param("RTL_RETURN_ALT"))
        over_home = (self.home[0], self.home[1], min(height, self.fence().high[2]))
        items = [MissionItem.waypoint(ref[0], ref[1], over_home[2], yaw), MissionItem.waypoint(*over_home, yaw),
                 MissionItem(ItemKind.LAND, over_home, yaw)]
        self.stack.start_mission(items)
        self._set_mode(Mode.RTL)
        return ACCEPTED

    def reposition(self, position, yaw: float | None) -> Verdict:
        """Fly to a point (K_E) and hold there (DO_REPOSITION)."""
        if not self.armed or self.landed_state is LandedState.ON_GROUND:
            return Verdict(False, "not flying")
        why = self.fence().target_violation(position)
        if why:
            return Verdict(False, f"target {why}")
        if yaw is not None and not math.isfinite(yaw):
            return Verdict(False, f"yaw {yaw} is not a finite angle")
        ref_yaw = float(self.stack.prefilter.state[0, 3])
        target_yaw = ref_yaw if yaw is None else unwrap_toward(yaw, ref_yaw)
        self.stack.start_mission(leg(self.stack.prefilter.state[0, :3], np.asarray(position, float), target_yaw,
                                     self._param("NAV_WP_SPACING")))
        self._set_mode(Mode.HOLD)
        return ACCEPTED

    def set_mission(self, items: list[MissionItem]) -> None:
        """A new (or cleared) mission, already in K_E. Flying it restarts at the first item; if the old one
        was being flown, the vehicle holds where it is rather than fly items that no longer exist."""
        self.mission = list(items)
        self.mission_start = 0
        self.mission_finished = False
        if self.mode is Mode.MISSION and self.armed:
            self._notify(M.MAV_SEVERITY_WARNING, "mission changed in flight: hold")
            self.hold()

    def start_mission(self, first: int | None = None) -> Verdict:
        if not self.mission:
            return Verdict(False, "no mission")
        if first is not None:
            if not 0 <= first < len(self.mission):
                return Verdict(False, f"no mission item {first}")
            self.mission_start = first
        why = self.mission_violation(self.mission[self.mission_start:])
        if why:
            return Verdict(False, why)
        if not self.armed:
            v = self.arm()
            if not v.accepted:
                return v
        items = self._flight_plan(self.mission[self.mission_start:])
        self.stack.start_mission(items, home=self.home)
        self.mission_finished = False
        self._set_mode(Mode.MISSION)
        return ACCEPTED

    def mission_violation(self, items: list[MissionItem]) -> str | None:
        """Why a mission (K_E) may not be flown from here: an item not finite, outside the geofence or, for
        take-offs, outside [0.2 m, NAV_MAX_ALT] above home; None when it may."""
        est = self.stack.estimate
        home = self.home if self.armed and self.home is not None else (None if est is None else est.position)
        if home is None:
            return None  # arming will refuse: no estimate
        fence, max_alt = self.fence(home), self._param("NAV_MAX_ALT")
        for item in items:
            if item.kind is ItemKind.TAKEOFF:
                h = item.position[2]
                if not 0.2 <= h <= max_alt:
                    return f"mission item {item.tag}: take-off height {h:.2f} m outside [0.2, {max_alt}]"
                point = (est.position[0], est.position[1], home[2] + h)
            elif item.kind is ItemKind.LAND:
                point = (item.position[0], item.position[1], fence.low[2] + geofence.MIN_TARGET_HEIGHT)
            else:
                point = item.position
            why = fence.target_violation(point)
            if why:
                return f"mission item {item.tag}: {why}"
            if item.kind is ItemKind.WAYPOINT and point[2] - home[2] > max_alt:
                return f"mission item {item.tag}: {point[2] - home[2]:.2f} m above home, above NAV_MAX_ALT {max_alt}"
        return None

    def offboard_setpoint(self, position=None, velocity=None, yaw: float | None = None) -> Verdict:
        """A SET_POSITION_TARGET_LOCAL_NED setpoint (already in K_E). As on PX4, setpoints alone change no
        mode: they must stream (within OFB_TIMEOUT) before DO_SET_MODE OFFBOARD is accepted, and in
        OFFBOARD the reference follows them; when they stop, the vehicle holds. A NaN yaw keeps the yaw.
        A setpoint outside the geofence, not finite or faster than MAX_OFFBOARD_SPEED is refused (a notice,
        at most one a second: setpoints have no acknowledgement) and does not count as streaming."""
        why = None
        if position is not None:
            why = self.fence().target_violation(position)
            why = why and f"position {why}"
        if why is None and velocity is not None:
            speed = float(np.linalg.norm(velocity))
            if not speed <= MAX_OFFBOARD_SPEED:
                why = f"velocity {speed:.3g} m/s above {MAX_OFFBOARD_SPEED} m/s"
        if why is None and yaw is not None and math.isinf(yaw):
            why = "yaw is infinite"
        if why:
            self.refusal_notice("offboard", f"offboard setpoint refused: {why}")
            return Verdict(False, why)
        if yaw is not None and math.isnan(yaw):
            yaw = None
        self._offboard_position = None if position is None else np.asarray(position, dtype=float).copy()
        self._offboard_velocity = np.zeros(3) if velocity is None else np.asarray(velocity, dtype=float)
        self._offboard_yaw = yaw
        self._offboard_ns = self.now_ns
        if self.mode is Mode.OFFBOARD:
            self._apply_offboard()
        return ACCEPTED

    def _offboard_fresh(self) -> bool:
        return self._offboard_ns is not None and (self.now_ns - self._offboard_ns) / NS <= self._param("OFB_TIMEOUT")

    def _apply_offboard(self) -> None:
        nav = self.stack.navigator
        if self._offboard_position is not None:
            nav.target = self._offboard_position.copy()
        if self._offboard_yaw is not None:
            nav.target_yaw = unwrap_toward(self._offboard_yaw, nav.target_yaw)

    def start_offboard(self) -> Verdict:
        if not self.armed or self.landed_state is LandedState.ON_GROUND:
            return Verdict(False, "not flying")
        if not self._offboard_fresh():
            return Verdict(False, "stream setpoints first")
        if self.failsafe and self.mode in (Mode.LAND, Mode.HOLD):
            return Verdict(False, f"failsafe active: {self.failsafe}")
        self.stack.start_mission([])
        self._set_mode(Mode.OFFBOARD)
        self._apply_offboard()
        return ACCEPTED

    def set_mode(self, mode: Mode) -> Verdict:
        return {
            Mode.HOLD: self.hold,
            Mode.TAKEOFF: self.takeoff,
            Mode.MISSION: self.start_mission,
            Mode.LAND: self.land,
            Mode.RTL: self.return_to_launch,
            Mode.OFFBOARD: self.start_offboard,
        }[mode]()

    # ----- the mission as the navigator flies it -----
    def _flight_plan(self, mission: list[MissionItem]) -> list[MissionItem]:
        """Mission items to navigator items (flightstack.guidance.flight_plan), from the floor with a take-off
        first (the prefilter is stale there: the plan starts from the estimate), in the air from the reference."""
        spacing, slowest = self._param("NAV_WP_SPACING"), min_cruise_speed(self.stack.params)
        if self.landed_state is LandedState.ON_GROUND:
            est = self.stack.estimate
            takeoff, start = takeoff_from_floor(mission, est.position, float(est.attitude[2]), self.home[2],
                                                self._param("MIS_TAKEOFF_ALT"))
            return [takeoff] + flight_plan(mission, start, takeoff.yaw, spacing, slowest)
        ref = self.stack.prefilter.state
        return flight_plan(mission, ref[0, :3].copy(), float(ref[0, 3]), spacing, slowest)

    # ----- per step -----
    def update(self, now_ns: int) -> None:
        """Called every control period after the flight stack's step."""
        self.now_ns = now_ns
        nav = self.stack.navigator
        if nav is not None and nav.passed:
            self.reached += nav.passed
            nav.passed.clear()
        b = self.stack.battery_voltage
        if b is not None:  # failsafe on a 1 s low-pass: one sample of spin-up sag is no empty battery
            alpha = self.stack.dt / (1.0 + self.stack.dt)
            self._battery_filtered = b if self._battery_filtered is None else self._battery_filtered + alpha * (
                b - self._battery_filtered)
        if self._was_armed and not self.armed:
            self._notify(M.MAV_SEVERITY_INFO, "disarmed (landed)")
        self._was_armed = self.armed
        if not self.armed:
            self.failsafe = None
            if self.mode is not Mode.HOLD:
                self._set_mode(Mode.HOLD)
            return
        if nav is not None and nav.phase in (Phase.HOLD, Phase.LANDED) and self.mode in (Mode.TAKEOFF, Mode.MISSION):
            if self.mode is Mode.MISSION:
                self.mission_finished = True
                self._notify(M.MAV_SEVERITY_INFO, "mission complete")
            self._set_mode(Mode.HOLD)
        if self.mode is Mode.OFFBOARD:
            self._offboard_step()
        self._check_failsafes()
        self._check_geofence()

    def _offboard_step(self) -> None:
        age = (self.now_ns - (self._offboard_ns or 0)) / NS
        if not self._offboard_fresh():
            self._notify(M.MAV_SEVERITY_WARNING, f"offboard setpoints stopped for {age:.1f} s: hold")
            self.hold()
            return
        nav = self.stack.navigator
        nav.target = self.fence().clamp_target(nav.target + self._offboard_velocity * self.stack.dt)

    def _check_geofence(self) -> None:
        """A breach (the estimate outside the fence, in the air) is met once per GF_ACTION: warn, hold at
        the nearest point inside, return, or land; it can be met again after the vehicle is back inside."""
        est = self.stack.estimate
        why = None if est is None else self.fence().violation(est.position)
        if why is None or self.landed_state is LandedState.ON_GROUND:
            self._fence_breached = False
            return
        action = self._param("GF_ACTION")
        if self._fence_breached or action == geofence.ACTION_NONE or self.mode is Mode.LAND:
            return
        self._fence_breached = True
        if action == geofence.ACTION_WARN:
            self._notify(M.MAV_SEVERITY_CRITICAL, f"geofence breached: {why}")
            return
        self.failsafe = "geofence"
        if action == geofence.ACTION_HOLD:
            self._notify(M.MAV_SEVERITY_CRITICAL, f"geofence breached: {why}: hold inside")
            self.reposition(self.fence().clamp_target(est.position, geofence.BREACH_HOLD_INSET), None)
        elif action == geofence.ACTION_RETURN and self.home is not None:
            self._notify(M.MAV_SEVERITY_CRITICAL, f"geofence breached: {why}: return to launch")
            self.return_to_launch()
        else:
            self._notify(M.MAV_SEVERITY_CRITICAL, f"geofence breached: {why}: landing")
            self.land()

    def _check_failsafes(self) -> None:
        if self.landed_state is LandedState.ON_GROUND:
            return
        if self.mode is Mode.LAND:
            return
        if self._param("FS_POS_ACTION") > 0 and self.pose_age_s() > self._param("FS_POS_TIMEOUT"):
            self._trigger("positioning lost: landing on dead reckoning", Mode.LAND)
            return
        b = self._battery_filtered
        if self._param("FS_BAT_ACTION") > 0 and b is not None and b < self._param("BAT_CRIT_V"):
            self._trigger(f"battery critical ({b:.2f} V): landing", Mode.LAND)
            return
        timeout = self._param("FS_GCS_TIMEOUT")
        if self._param("FS_GCS_ACTION") > 0 and self._last_gcs_ns is not None and timeout > 0:
            silent = (self.now_ns - self._last_gcs_ns) / NS
            if silent > timeout + self._param("FS_GCS_HOLD_T"):
                self._trigger(f"ground station lost for {silent:.0f} s: landing", Mode.LAND)
            elif silent > timeout and self.failsafe is None:
                self.failsafe = "gcs"
                self._notify(M.MAV_SEVERITY_CRITICAL, f"ground station lost for {silent:.0f} s: hold")
                self.hold()
            elif silent <= timeout and self.failsafe == "gcs":
                self.failsafe = None
                self._notify(M.MAV_SEVERITY_INFO, "ground station back")

    def _trigger(self, text: str, mode: Mode) -> None:
        self.failsafe = text
        self._notify(M.MAV_SEVERITY_CRITICAL, text)
        self.land() if mode is Mode.LAND else self.hold()
