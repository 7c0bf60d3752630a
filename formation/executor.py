"""Flying a formation plan with real vehicles: a sans-IO executor on plain values.

Every update hands it what is known of each vehicle (`VehicleReport`: its clock, estimate, armed, mode, pre-arm
state, REF_TF_POS) and takes back what to ask of the vehicles (`Setpoint`, `SetMode`, `Arm`, `TakeOff`, `Land`,
`ReadParam`, `SetParam`, `StreamPositions`); the callers turn those into MAVLink (groundstation/formation_link.py,
used by the ground station's Formation tab and by `quadstack formation run`). Positions in K_E (m, z up, the
floor at the room's centre), times in s of the vehicles' own clocks (their LOCAL_POSITION_NED time_boot_ms):
the executor's clock is the slowest vehicle's time since it was first heard, so `quadstack sitl --speed X` flies
it X times faster and a stalled simulation stalls it. In order:
1. every vehicle heard; LOCAL_POSITION_NED asked for at TELEMETRY_HZ; REF_TF_POS read. Each vehicle stands on
   the floor below its start (within START_XY_TOLERANCE_M) or hovers within START_TOLERANCE_M of it; the
   vertical columns it takes off (or lands) in are ds apart from every other vehicle. Else nothing is flown.
2. REF_TF_POS set to the flight's prefilter time constant (formation.setpoints.FlightProgram undoes the
   prefilter); the vehicles on the floor armed once their pre-arm checks pass and taken off straight up to
   their starts' heights (NAV_TAKEOFF, relative), until all hover there;
3. OFFBOARD: the starts streamed, OFFBOARD asked for after LEAD_S of them (a vehicle refuses it without a
   fresh stream), until every vehicle reports OFFBOARD, then PRE_ROLL_S more, then the plan on
   the program's smooth common clock, every SETPOINT_PERIOD_S, and HOLD_AT_TARGETS_S of plan time at the
   targets (the arrival errors are taken at its end);
4. the end the operator chose: HOLD there (Finish.HOLD), or the plan flown backwards to the starts and every
   vehicle landed straight down (Finish.LAND: landing from the targets would not be safe, targets more than
   c ds apart may stand above one another); then REF_TF_POS restored.
Whenever two estimates come closer than ds - margin, a vehicle refuses OFFBOARD or leaves it, or the operator
aborts, every vehicle is put in HOLD and the executor stops there (aborted). Requests are repeated every RETRY_S
until their effect shows in the reports, at most MAX_TRIES times.

Missions would be the other way to fly a plan, and the worse one: the vehicles' waypoint switching waits on
each vehicle's own position, so they lose the common clock on which the plan's safety proof rests.
"""

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from formation.setpoints import FLIGHT_TF_POS, HOLD_AT_TARGETS_S, FlightProgram, PlanSetpoints, there_and_back

SETPOINT_PERIOD_S = 0.02  # s between setpoint batches (OFFBOARD's stream timeout is 0.5 s)
TELEMETRY_HZ = 50.0  # LOCAL_POSITION_NED rate asked of every vehicle
RETRY_S = 1.0  # s before a request without effect is repeated
MAX_TRIES = 10
START_XY_TOLERANCE_M = 0.3  # a vehicle on the floor must stand this close below its start
START_TOLERANCE_M = 0.3  # a hovering vehicle must be this close to its start
TAKEOFF_TOLERANCE_M = 0.05  # after take-off every vehicle this close to its start's height, and
STILL_MPS = 0.05  # this slow, before OFFBOARD
LEAD_S = 0.5  # s of setpoints at the starts before OFFBOARD is asked for
PRE_ROLL_S = 2.0  # s of setpoints at the starts, every vehicle in OFFBOARD, before the program's clock reaches 0
SETTLE_AFTER_S = 2.0  # s of setpoints at the starts after the return, before landing
PHASE_TIMEOUT_S = 90.0  # s for the pre-arm checks and take-off, for OFFBOARD, and for the landing
DEFAULT_MARGIN_M = 0.15  # HOLD all when two estimates come closer than ds - this
ARRIVAL_TOLERANCE_M = 0.10
TF_PARAM = "REF_TF_POS"


class Phase(Enum):
    CONNECT = "connect"  # waiting for every vehicle's clock and position
    CONFIGURE = "configure"  # telemetry rate, REF_TF_POS read and set, the stances checked
    TAKEOFF = "takeoff"  # arm and climb to the starts (vehicles on the floor)
    OFFBOARD = "offboard"  # the starts streamed until every vehicle is in OFFBOARD
    PLAN = "plan"  # the plan, the hold at the targets (and with Finish.LAND the plan back)
    HOLD = "hold"  # Finish.HOLD: every vehicle to HOLD at its target
    LAND = "land"
    RESTORE = "restore"  # REF_TF_POS back to what it was
    DONE = "done"
    ABORTED = "aborted"  # every vehicle in HOLD where it is


class Finish(Enum):
    HOLD = "hold"  # hold at the targets
    LAND = "land"  # fly the plan back to the starts and land straight down


@dataclass
class VehicleReport:
    """What is known of one vehicle now. time_s: its clock (s), None before its first position; position (m)
    and velocity (m/s) in K_E; mode: PX4's name (HOLD, TAKEOFF, OFFBOARD, LAND, ...); in_air: its landed state
    says so; ready: its pre-arm checks pass; tf_pos: its REF_TF_POS (s) as last reported, None if unknown."""

    time_s: float | None
    position: np.ndarray
    velocity: np.ndarray
    armed: bool = False
    mode: str = "unknown"
    in_air: bool = False
    ready: bool = False
    tf_pos: float | None = None


@dataclass(frozen=True)
class Setpoint:
    """A position (m, K_E) and velocity (m/s, K_E) setpoint for OFFBOARD."""

    system_id: int
    position: np.ndarray
    velocity: np.ndarray


@dataclass(frozen=True)
class SetMode:
    system_id: int
    mode: str  # "OFFBOARD" or "HOLD"


@dataclass(frozen=True)
class Arm:
    system_id: int


@dataclass(frozen=True)
class TakeOff:
    system_id: int
    height: float  # m above where the vehicle stands


@dataclass(frozen=True)
class Land:
    system_id: int


@dataclass(frozen=True)
class ReadParam:
    system_id: int
    name: str


@dataclass(frozen=True)
class SetParam:
    system_id: int
    name: str
    value: float


@dataclass(frozen=True)
class StreamPositions:
    system_id: int
    hz: float  # LOCAL_POSITION_NED messages a second


@dataclass
class _Request:
    """Actions repeated until done() holds: what to send, when last sent (executor s), how often."""

    actions: list
    done: object
    what: str
    sent_s: float = -math.inf
    tries: int = 0


@dataclass
class ExecutorResult:
    """The executor's outcome: distances in m, plan times in s. flown: (plan time, least estimated pairwise
    distance) while the plan flies, one row per setpoint batch (Fig. 4.18 flown)."""

    phase: str
    aborted: bool = False
    reason: str | None = None
    arrival_error_m: list[float] = field(default_factory=list)
    min_estimated_distance_m: float = math.inf
    min_estimated_pair: tuple[int, int] | None = None  # system ids
    min_estimated_t_s: float | None = None  # plan time (the return starts at makespan + HOLD_AT_TARGETS_S)
    program_t0_s: float | None = None  # the vehicles' clock (s, the last-heard vehicle's) at the program's time 0
    flown: list[tuple[float, float]] = field(default_factory=list)

    def as_json(self, ds: float) -> dict:
        arrival = self.arrival_error_m
        return {"phase": self.phase, "aborted": self.aborted, "reason": self.reason, "ds_m": ds,
                "arrival_error_m": [round(e, 4) for e in arrival],
                "max_arrival_error_m": round(max(arrival), 4) if arrival else None,
                "all_arrived": bool(arrival) and max(arrival) <= ARRIVAL_TOLERANCE_M,
                "min_estimated_distance_m": (round(self.min_estimated_distance_m, 4)
                                             if math.isfinite(self.min_estimated_distance_m) else None),
                "min_estimated_pair": list(self.min_estimated_pair) if self.min_estimated_pair else None,
                "min_estimated_t_s": (round(self.min_estimated_t_s, 2)
                                      if self.min_estimated_t_s is not None else None),
                "program_t0_s": None if self.program_t0_s is None else round(self.program_t0_s, 3),
                "finished": self.phase == Phase.DONE.value}


def closest_pair(positions: np.ndarray) -> tuple[float, int, int]:
    """(distance m, i, j) of the two closest rows of positions (N x 3, N >= 2), i < j."""
    i, j = np.triu_indices(len(positions), 1)
    d = np.linalg.norm(positions[i] - positions[j], axis=1)
    k = int(np.argmin(d))
    return float(d[k]), int(i[k]), int(j[k])


def with_hold(paths: list[np.ndarray], hold_s: float) -> list[np.ndarray]:
    """Each path (k x 4) with its end held until makespan + hold_s (s)."""
    makespan = max(float(p[-1, 0]) for p in paths)
    return [np.vstack([p, [makespan + hold_s, *p[-1, 1:]]]) for p in (np.asarray(q, float).reshape(-1, 4)
                                                                      for q in paths)]


class FormationExecutor:
    """Flies `paths` (a plan's breakpoints, k x 4: t s, x, y, z m in K_E) with the vehicles system_ids.

    Call `update(reports)` with every vehicle's `VehicleReport` after each batch of telemetry (and at least every
    SETPOINT_PERIOD_S of vehicle time) and send what it returns; `refused` when a vehicle refuses a request.
    `result` says how it went; `finished` when there is nothing more to do (DONE or ABORTED)."""

    def __init__(self, paths: list[np.ndarray], system_ids: list[int], ds: float, margin: float = DEFAULT_MARGIN_M,
                 finish: Finish = Finish.LAND, tf_pos: float = FLIGHT_TF_POS):
        if len(paths) != len(system_ids) or len(set(system_ids)) != len(system_ids):
            raise ValueError("one distinct system id per path")
        if not 0.0 <= margin < ds:
            raise ValueError("the margin must lie in [0, ds)")
        self.plan = PlanSetpoints(paths)
        flown = there_and_back(paths, HOLD_AT_TARGETS_S) if finish is Finish.LAND else with_hold(paths,
                                                                                                 HOLD_AT_TARGETS_S)
        self.program = FlightProgram(flown, tf_pos)
        self.system_ids = list(system_ids)
        self.ds, self.margin, self.finish, self.tf_pos = ds, margin, finish, tf_pos
        self.phase = Phase.CONNECT
        self.result = ExecutorResult(self.phase.value)
        self.now_s: float | None = None  # the executor's clock: the slowest vehicle's time since first heard
        self.reports: dict[int, VehicleReport] = {}
        self._first_heard_s: dict[int, float] = {}  # each vehicle's clock when first heard
        self._tf_original: dict[int, float] = {}
        self._requests: list[_Request] = []
        self._phase_since_s = 0.0
        self._plan_t0_s: float | None = None  # executor time at which the program's flight time is 0
        self._last_setpoint_s = -math.inf
        self._offboard_asked = False
        self._to_take_off: list[int] = []  # system ids on the floor, not yet armed
        self._taken_off: set[int] = set()  # system ids the executor takes off
        self._denials: dict[int, str] = {}  # each vehicle's last refusal
        self._steps = {Phase.CONNECT: self._connect, Phase.CONFIGURE: self._configure, Phase.TAKEOFF: self._takeoff,
                       Phase.OFFBOARD: self._offboard, Phase.PLAN: self._plan, Phase.HOLD: self._hold,
                       Phase.LAND: self._land, Phase.RESTORE: self._restore, Phase.DONE: lambda out: None}

    # ----- state -----
    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.ABORTED)

    @property
    def active(self) -> bool:
        """Whether it still flies (or waits to fly) the plan."""
        return not self.finished

    @property
    def pending(self) -> bool:
        """Whether requests still wait for their effect (after an abort: vehicles not yet seen in HOLD)."""
        return bool(self._requests)

    def flight_time(self) -> float | None:
        """The program's flight time (s), once it runs."""
        return None if self._plan_t0_s is None or self.now_s is None else self.now_s - self._plan_t0_s

    def plan_time(self) -> float:
        """The plan time (s) the vehicles are at: 0 until the program runs, at most the makespan."""
        t = self.flight_time()
        return 0.0 if t is None else min(self.program.plan_time(t), self.plan.makespan)

    # ----- input -----
    def update(self, reports: dict[int, VehicleReport]) -> list:
        """Every vehicle's report now (vehicles without one are not heard yet); the actions to send now."""
        self.reports = {s: reports[s] for s in self.system_ids if s in reports}
        self._advance_clock()
        out: list = []
        if self.now_s is None or (self.finished and not self._requests):
            return out
        self._check_proximity()
        if self.phase is not Phase.ABORTED:
            self._steps[self.phase](out)
        self._send_requests(out)
        self.result.phase = self.phase.value
        return out

    def refused(self, system_id: int, what: str, text: str) -> None:
        """A vehicle refused a request (its COMMAND_ACK or parameter answer): a refused OFFBOARD holds them all;
        others are repeated, and their refusal is the reason if they never take effect."""
        self._denials[system_id] = f"{what} refused ({text})"
        if what == "OFFBOARD" and self.phase in (Phase.OFFBOARD, Phase.PLAN):
            self.abort(f"vehicle {system_id} refused OFFBOARD ({text})")

    def abort(self, reason: str) -> None:
        """Every vehicle to HOLD where it is, stop streaming, stop there (aborted)."""
        if self.finished:
            return
        self.phase = Phase.ABORTED
        self.result.phase, self.result.aborted, self.result.reason = self.phase.value, True, reason
        self._requests = []
        for s in self.system_ids:
            self._request([SetMode(s, "HOLD")], lambda s=s: self._mode(s) == "HOLD", f"vehicle {s} to HOLD")

    def _advance_clock(self) -> None:
        for s, r in self.reports.items():
            if r.time_s is not None and s not in self._first_heard_s:
                self._first_heard_s[s] = r.time_s
        if len(self._first_heard_s) < len(self.system_ids):
            return
        now = min(self.reports[s].time_s - self._first_heard_s[s] for s in self.system_ids)
        self.now_s = now if self.now_s is None else max(self.now_s, now)

    # ----- phases -----
    def _connect(self, out) -> None:
        if all(np.all(np.isfinite(self.reports[s].position)) for s in self.system_ids):
            self._enter(Phase.CONFIGURE)
            for s in self.system_ids:
                out.append(StreamPositions(s, TELEMETRY_HZ))
                self._request([ReadParam(s, TF_PARAM)], lambda s=s: self.reports[s].tf_pos is not None,
                              f"vehicle {s} {TF_PARAM} read")

    def _configure(self, out) -> None:
        """Check the stances, remember and set REF_TF_POS, then take off (or, all hovering, go OFFBOARD)."""
        if self._requests:
            return
        if not self._tf_original:
            why = self._misplaced()
            if why:
                self.abort(why)
                return
            self._tf_original = {s: self.reports[s].tf_pos for s in self.system_ids}
            for s in self.system_ids:
                self._request([SetParam(s, TF_PARAM, self.tf_pos)],
                              lambda s=s: abs(self.reports[s].tf_pos - self.tf_pos) < 1e-6, f"vehicle {s} {TF_PARAM} set")
            return
        self._enter(Phase.TAKEOFF)

    def _misplaced(self) -> str | None:
        """Why the vehicles cannot fly the plan from where they are, or None; who takes off in `_to_take_off`."""
        self._to_take_off = []
        for k, s in enumerate(self.system_ids):
            r, start = self.reports[s], self.plan.start(k)
            if r.armed and r.in_air:
                off = float(np.linalg.norm(r.position - start))
                if off > START_TOLERANCE_M:
                    return f"vehicle {s} hovers {off:.2f} m from its start (at most {START_TOLERANCE_M:g} m)"
            else:
                off = float(np.linalg.norm(r.position[:2] - start[:2]))
                if off > START_XY_TOLERANCE_M:
                    return f"vehicle {s} stands {off:.2f} m from below its start (at most {START_XY_TOLERANCE_M:g} m)"
                self._to_take_off.append(s)
        climbing = set(self._to_take_off)
        xy = {s: self.reports[s].position[:2] for s in self.system_ids}
        if self.finish is Finish.LAND:  # every vehicle comes down in the column below its start
            climbing = set(self.system_ids)
            xy = {s: self.plan.start(k)[:2] for k, s in enumerate(self.system_ids)}
        for a, sa in enumerate(self.system_ids):
            for sb in self.system_ids[a + 1:]:
                apart = float(np.linalg.norm(xy[sa] - xy[sb]))
                if (sa in climbing or sb in climbing) and apart < self.ds:
                    return (f"vehicles {sa} and {sb} would climb or descend {apart:.2f} m apart, closer than ds "
                            f"({self.ds:g} m)")
        return None

    def _takeoff(self, out) -> None:
        """Arm and take off the vehicles on the floor as their pre-arm checks pass; OFFBOARD once all hover."""
        for k, s in enumerate(self.system_ids):
            if s in self._to_take_off and self.reports[s].ready:
                self._to_take_off.remove(s)
                height = float(self.plan.start(k)[2] - self.reports[s].position[2])
                self._request([Arm(s), TakeOff(s, height)], lambda s=s: self.reports[s].armed and (
                    self._mode(s) == "TAKEOFF" or self.reports[s].in_air), f"vehicle {s} take-off")
        timed_out = self.now_s - self._phase_since_s > PHASE_TIMEOUT_S
        if self._to_take_off or self._requests:
            if timed_out:
                self.abort(f"vehicles {self._to_take_off} did not pass their pre-arm checks" if self._to_take_off
                           else "the take-off did not start")
            return
        if all(self._at_start(k, s) for k, s in enumerate(self.system_ids)):
            self._enter(Phase.OFFBOARD)
            self._offboard_asked = False
        elif timed_out:
            self.abort("the take-off did not reach every start")

    def _at_start(self, k: int, system_id: int) -> bool:
        """Still, and (taken off) holding at its start's height."""
        r = self.reports[system_id]
        if np.linalg.norm(r.velocity) >= STILL_MPS:
            return False
        return system_id not in self._taken_off or (
            r.mode == "HOLD" and abs(r.position[2] - self.plan.start(k)[2]) < TAKEOFF_TOLERANCE_M)

    def _offboard(self, out) -> None:
        """The starts streamed; OFFBOARD asked for after LEAD_S of stream (a vehicle refuses it without one)."""
        self._stream(out)
        if not self._offboard_asked:
            if self.now_s - self._phase_since_s >= LEAD_S:
                self._offboard_asked = True
                for s in self.system_ids:
                    self._request([SetMode(s, "OFFBOARD")], lambda s=s: self._mode(s) == "OFFBOARD",
                                  f"vehicle {s} to OFFBOARD")
        elif not self._requests:
            self._enter(Phase.PLAN)
            self._plan_t0_s = self.now_s + PRE_ROLL_S
            self.result.program_t0_s = self._plan_t0_s + max(self._first_heard_s.values())
        elif self.now_s - self._phase_since_s > PHASE_TIMEOUT_S:
            self.abort("not every vehicle went to OFFBOARD")

    def _plan(self, out) -> None:
        self._stream(out)
        t = self.flight_time()
        arrival_t = self.program.flight_time(self.plan.makespan + HOLD_AT_TARGETS_S)
        if not self.result.arrival_error_m and t >= arrival_t:
            self.result.arrival_error_m = [float(np.linalg.norm(self.reports[s].position - self.plan.end(k)))
                                           for k, s in enumerate(self.system_ids)]
        left = [s for s in self.system_ids if self._mode(s) != "OFFBOARD"]
        if left:
            self.abort(f"vehicles {left} left OFFBOARD")
        elif self.finish is Finish.HOLD and t >= arrival_t:
            self._enter(Phase.HOLD)
            for s in self.system_ids:
                self._request([SetMode(s, "HOLD")], lambda s=s: self._mode(s) == "HOLD", f"vehicle {s} to HOLD")
        elif self.finish is Finish.LAND and t >= self.program.duration + SETTLE_AFTER_S:
            self._enter(Phase.LAND)
            for s in self.system_ids:
                self._request([Land(s)], lambda s=s: not self.reports[s].armed or self._mode(s) == "LAND",
                              f"vehicle {s} to LAND")

    def _hold(self, out) -> None:
        if not self._requests:
            self._restore_tf()

    def _land(self, out) -> None:
        if self._requests:
            return
        if all(not self.reports[s].armed for s in self.system_ids):
            self._restore_tf()
        elif self.now_s - self._phase_since_s > PHASE_TIMEOUT_S:
            self.abort("the landing did not end with every vehicle disarmed")

    def _restore_tf(self) -> None:
        self._enter(Phase.RESTORE)
        for s, value in self._tf_original.items():
            self._request([SetParam(s, TF_PARAM, value)], lambda s=s, v=value: abs(self.reports[s].tf_pos - v) < 1e-6,
                          f"vehicle {s} {TF_PARAM} restored")

    def _restore(self, out) -> None:
        if not self._requests:
            self._enter(Phase.DONE)

    # ----- helpers -----
    def _mode(self, system_id: int) -> str:
        return self.reports[system_id].mode if system_id in self.reports else "unknown"

    def _enter(self, phase: Phase) -> None:
        if phase is Phase.TAKEOFF:
            self._taken_off = set(self._to_take_off)
        self.phase, self._phase_since_s = phase, self.now_s

    def _stream(self, out) -> None:
        """The setpoints of the program's clock, every SETPOINT_PERIOD_S; the least distance flown, while it runs."""
        if self.now_s - self._last_setpoint_s < SETPOINT_PERIOD_S - 1e-6:
            return
        self._last_setpoint_s = self.now_s
        t = self.flight_time()
        for k, s in enumerate(self.system_ids):
            out.append(Setpoint(s, *self.program.setpoint(k, -1.0 if t is None else t)))
        if t is not None and t >= 0.0 and len(self.system_ids) >= 2:
            d, _, _ = closest_pair(np.array([self.reports[s].position for s in self.system_ids]))
            self.result.flown.append((self.program.plan_time(t), d))

    def _check_proximity(self) -> None:
        """HOLD all when two estimates are closer than ds - margin; the least distance while the plan flies."""
        if self.phase not in (Phase.TAKEOFF, Phase.OFFBOARD, Phase.PLAN, Phase.HOLD, Phase.LAND) or len(
                self.system_ids) < 2 or len(self.reports) < len(self.system_ids):
            return
        positions = np.array([self.reports[s].position for s in self.system_ids])
        d, i, j = closest_pair(positions)
        pair = (self.system_ids[i], self.system_ids[j])
        t = self.flight_time()
        if self.phase is Phase.PLAN and t is not None and t >= 0.0 and d < self.result.min_estimated_distance_m:
            self.result.min_estimated_distance_m, self.result.min_estimated_pair = d, pair
            self.result.min_estimated_t_s = self.program.plan_time(t)
        if d < self.ds - self.margin:
            self.abort(f"vehicles {pair[0]} and {pair[1]} estimated {d:.3f} m apart, below ds - margin "
                       f"({self.ds - self.margin:.3f} m): every vehicle to HOLD")

    def _request(self, actions: list, done, what: str) -> None:
        self._requests.append(_Request(actions, done, what))

    def _send_requests(self, out) -> None:
        pending = []
        for r in self._requests:
            if r.done():
                continue
            if self.now_s - r.sent_s >= RETRY_S:
                if r.tries >= MAX_TRIES:
                    if self.phase is not Phase.ABORTED:
                        denial = self._denials.get(r.actions[0].system_id)
                        self.abort(f"{r.what}: no effect after {MAX_TRIES} tries" + (f" ({denial})" if denial else ""))
                        return self._send_requests(out)
                    continue
                r.sent_s, r.tries = self.now_s, r.tries + 1
                out.extend(r.actions)
            pending.append(r)
        self._requests = pending
