"""Flying a formation plan over MAVLink: a sans-IO executor, fed the vehicles' messages, returning what to send.

The vehicles are PX4-identity MAVLink systems (quadstack sitl) whose LOCAL_POSITION_NED shares the plan's
origin (the floor at the room's centre); vehicle k of the plan is system id system_ids[k] and stands below
its start. In order:
1. every vehicle heard (HEARTBEAT); LOCAL_POSITION_NED asked for at 50 Hz; REF_TF_POS read, then set to the
   flight's prefilter time constant (the setpoints undo the prefilter: formation.setpoints.FlightProgram);
2. armed, taken off straight up to its start's height (NAV_TAKEOFF, relative), until all hover there;
3. OFFBOARD: SET_POSITION_TARGET_LOCAL_NED (position and velocity) streamed every SETPOINT_PERIOD_S of the
   vehicles' SIMULATED time (their time_boot_ms), so `--speed` changes nothing; the plan there, a hold at the
   targets (the arrival errors are taken at its end), the plan back, on the program's smooth common clock;
4. LAND, every vehicle disarmed, REF_TF_POS restored.
Whenever two position estimates come closer than ds - margin, every vehicle is put in HOLD (AUTO.LOITER) and
the executor stops there (aborted). Requests are repeated every RETRY_S of simulated time until their effect
shows in the telemetry, at most MAX_TRIES times. Positions in K_E (m, z up); the wire is NED (frames/ned.py).

Missions would be the other way to fly a plan, and the worse one: the vehicles' waypoint switching waits on
each vehicle's position, so the vehicles lose the common clock on which the plan's safety proof rests.
"""

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from pymavlink.dialects.v20 import common as M

from formation.setpoints import FLIGHT_TF_POS, HOLD_AT_TARGETS_S, FlightProgram, PlanSetpoints, there_and_back
from frames.ned import enu_to_ned, ned_to_enu

# PX4's custom_mode: main mode in bits 16-23, AUTO sub-mode in bits 24-31 (flightstack/mavlink/modes.py)
PX4_AUTO, PX4_OFFBOARD = 4, 6
PX4_TAKEOFF, PX4_LOITER, PX4_LAND = 2, 3, 6

SETPOINT_PERIOD_S = 0.02  # simulated s between setpoint batches
TELEMETRY_HZ = 50.0  # LOCAL_POSITION_NED rate asked of every vehicle
RETRY_S = 1.0  # simulated s before a request without effect is repeated
MAX_TRIES = 10
START_XY_TOLERANCE_M = 0.3  # a vehicle must stand this close below its start
START_TOLERANCE_M = 0.05  # every vehicle this close to its start's height, and
START_STILL_MPS = 0.05  # this slow, before the setpoints start
PRE_ROLL_S = 2.0  # simulated s of setpoints at the starts before the program's clock reaches 0
SETTLE_AFTER_S = 2.0  # simulated s of setpoints at the starts after the return, before landing
PHASE_TIMEOUT_S = 90.0  # simulated s for the take-off and for the landing
DEFAULT_MARGIN_M = 0.15  # HOLD all when two estimates come closer than ds - this
ARRIVAL_TOLERANCE_M = 0.10
AIRBORNE_M = 0.3  # an estimate this high is off the floor (flightstack/geofence.py AIRBORNE_HEIGHT)
TYPE_MASK_POSITION_VELOCITY = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
                               | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
                               | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
PARAM = b"REF_TF_POS"


class Phase(Enum):
    CONNECT = "connect"  # waiting for every vehicle's heartbeat and position
    CONFIGURE = "configure"  # telemetry rate, REF_TF_POS read and set
    TAKEOFF = "takeoff"  # arm and climb to the starts
    OFFBOARD = "offboard"  # setpoints at the starts until every vehicle is in OFFBOARD
    PLAN = "plan"  # the plan there, the hold, the plan back
    LAND = "land"
    RESTORE = "restore"  # REF_TF_POS back to what it was
    DONE = "done"
    ABORTED = "aborted"  # every vehicle in HOLD, or a request that never took effect


@dataclass
class VehicleView:
    """What the executor knows of one vehicle from its telemetry (K_E, m; simulated ms)."""

    system_id: int
    heard: bool = False
    armed: bool = False
    main_mode: int = -1
    sub_mode: int = -1
    position: np.ndarray | None = None
    velocity: np.ndarray | None = None
    tf_pos_original: float | None = None
    tf_pos: float | None = None
    denial: str | None = None  # the last COMMAND_ACK that refused a command

    @property
    def holding(self) -> bool:
        return self.main_mode == PX4_AUTO and self.sub_mode == PX4_LOITER

    @property
    def offboard(self) -> bool:
        return self.main_mode == PX4_OFFBOARD


@dataclass
class _Request:
    """A request repeated until done() holds: the messages to send, when last sent, how often."""

    messages: list  # [(system id, message)]
    done: object
    what: str
    sent_s: float = -math.inf
    tries: int = 0


@dataclass
class ExecutorResult:
    """The executor's outcome: distances in m, times in simulated s."""

    phase: str
    aborted: bool
    reason: str | None
    arrival_error_m: list[float] = field(default_factory=list)
    min_estimated_distance_m: float = math.inf
    min_estimated_pair: tuple[int, int] | None = None  # system ids
    min_estimated_t_s: float | None = None  # plan time (the return starts at makespan + HOLD_AT_TARGETS_S)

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
                "landed": self.phase == Phase.DONE.value}


class FormationExecutor:
    """Flies `paths` (a plan's breakpoints, k x 4: t s, x, y, z m in K_E) with the vehicles system_ids.

    Feed every message from the vehicles to `receive`; call `tick()` after each batch (and at least every
    SETPOINT_PERIOD_S of simulated time) and send what it returns, [(system id, pymavlink message)]. Time is
    the vehicles' simulated time from their LOCAL_POSITION_NED. `result` says how it went; `finished` when
    there is nothing more to do (DONE or ABORTED)."""

    def __init__(self, paths: list[np.ndarray], system_ids: list[int], ds: float,
                 margin: float = DEFAULT_MARGIN_M, tf_pos: float = FLIGHT_TF_POS):
        if len(paths) != len(system_ids) or len(set(system_ids)) != len(system_ids):
            raise ValueError("one distinct system id per path")
        if not 0.0 <= margin < ds:
            raise ValueError("the margin must lie in [0, ds)")
        self.plan = PlanSetpoints(paths)
        self.program = FlightProgram(there_and_back(paths, HOLD_AT_TARGETS_S), tf_pos)
        self.system_ids = list(system_ids)
        self.vehicles = {s: VehicleView(s) for s in system_ids}
        self.ds, self.margin, self.tf_pos = ds, margin, tf_pos
        self.phase = Phase.CONNECT
        self.result = ExecutorResult(self.phase.value, False, None)
        self.now_s: float | None = None  # the vehicles' simulated time
        self._requests: list[_Request] = []
        self._phase_since_s: float | None = None
        self._plan_t0_s: float | None = None  # simulated time at which the program's flight time is 0
        self._last_setpoint_s = -math.inf
        self._steps = {Phase.CONNECT: self._connect, Phase.CONFIGURE: self._configure, Phase.TAKEOFF: self._takeoff,
                       Phase.OFFBOARD: self._offboard, Phase.PLAN: self._plan, Phase.LAND: self._land,
                       Phase.RESTORE: self._restore, Phase.DONE: lambda out: None}

    # ----- input -----
    def receive(self, msg) -> None:
        """One decoded message from a vehicle (others are ignored)."""
        v = self.vehicles.get(msg.get_srcSystem())
        if v is None or msg.get_srcComponent() != 1:
            return
        kind = msg.get_type()
        time_ms = getattr(msg, "time_boot_ms", None)
        if time_ms is not None:
            self.now_s = max(self.now_s or 0.0, time_ms / 1000.0)
        if kind == "HEARTBEAT":
            v.heard = True
            v.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            v.main_mode, v.sub_mode = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
        elif kind == "LOCAL_POSITION_NED":
            v.position = ned_to_enu([msg.x, msg.y, msg.z])
            v.velocity = ned_to_enu([msg.vx, msg.vy, msg.vz])
            self._check_proximity()
        elif kind == "COMMAND_ACK" and msg.result not in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS):
            v.denial = f"command {msg.command} refused (MAV_RESULT {msg.result})"
        elif kind == "PARAM_VALUE" and msg.param_id == PARAM.decode():
            if v.tf_pos_original is None:
                v.tf_pos_original = float(msg.param_value)
            v.tf_pos = float(msg.param_value)

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.ABORTED)

    @property
    def pending(self) -> bool:
        """Whether requests still wait for their effect (after an abort: vehicles not yet seen in HOLD)."""
        return bool(self._requests)

    def flight_time(self) -> float | None:
        """The program's flight time (s), once it runs."""
        return None if self._plan_t0_s is None or self.now_s is None else self.now_s - self._plan_t0_s

    # ----- output -----
    def tick(self) -> list[tuple[int, object]]:
        """Advance the state machine on the current simulated time; the messages to send now."""
        out: list[tuple[int, object]] = []
        if self.finished and not self._requests:
            return out
        if self.phase is not Phase.ABORTED:
            self._steps[self.phase](out)
        self._send_requests(out)
        self.result.phase = self.phase.value
        return out

    def abort(self, reason: str) -> None:
        """Every vehicle to HOLD, stop streaming, stop there (aborted)."""
        if self.phase is Phase.ABORTED:
            return
        self.phase = Phase.ABORTED
        self.result.aborted, self.result.reason = True, reason
        self._requests = []
        for s in self.system_ids:
            self._request(s, [self._mode_command(s, PX4_AUTO, PX4_LOITER)], lambda v=self.vehicles[s]: v.holding,
                          f"vehicle {s} to HOLD")

    # ----- phases -----
    def _connect(self, out) -> None:
        if all(v.heard for v in self.vehicles.values()):
            self._enter(Phase.CONFIGURE)
            for s in self.system_ids:
                v = self.vehicles[s]
                self._request(s, [self._command(s, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                                1e6 / TELEMETRY_HZ)], lambda v=v: v.position is not None,
                              f"vehicle {s} LOCAL_POSITION_NED")
                self._request(s, [M.MAVLink_param_request_read_message(s, 1, PARAM, -1)],
                              lambda v=v: v.tf_pos_original is not None, f"vehicle {s} REF_TF_POS read")

    def _configure(self, out) -> None:
        """Read REF_TF_POS and check the starts; set REF_TF_POS (on the ground: it may not change armed); take off."""
        if self._requests:
            return
        if any(v.tf_pos is None or abs(v.tf_pos - self.tf_pos) >= 1e-6 for v in self.vehicles.values()):
            misplaced = self._misplaced()
            if misplaced:
                self.abort(misplaced)
                return
            for s in self.system_ids:
                self._request(s, [self._param_set(s, self.tf_pos)],
                              lambda v=self.vehicles[s]: abs(v.tf_pos - self.tf_pos) < 1e-6, f"vehicle {s} REF_TF_POS set")
            return
        self._enter(Phase.TAKEOFF)
        for k, s in enumerate(self.system_ids):
            v = self.vehicles[s]
            height = float(self.plan.start(k)[2] - v.position[2])
            self._request(s, [self._command(s, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0),
                              self._command(s, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, height)],
                          lambda v=v: v.armed and (v.sub_mode == PX4_TAKEOFF or v.position[2] > AIRBORNE_M),
                          f"vehicle {s} take-off")

    def _misplaced(self) -> str | None:
        """Why a vehicle cannot climb straight to its start, or None."""
        for k, s in enumerate(self.system_ids):
            off = float(np.linalg.norm(self.vehicles[s].position[:2] - self.plan.start(k)[:2]))
            if off > START_XY_TOLERANCE_M:
                return f"vehicle {s} stands {off:.2f} m from below its start"
        return None

    def _takeoff(self, out) -> None:
        if self._requests:
            return
        ready = all(v.holding and abs(v.position[2] - self.plan.start(k)[2]) < START_TOLERANCE_M
                    and np.linalg.norm(v.velocity) < START_STILL_MPS
                    for k, v in enumerate(self.vehicles[s] for s in self.system_ids))
        if ready:
            self._enter(Phase.OFFBOARD)
            self._plan_t0_s = self.now_s + PRE_ROLL_S
            for s in self.system_ids:
                self._request(s, [self._mode_command(s, PX4_OFFBOARD, 0)], lambda v=self.vehicles[s]: v.offboard,
                              f"vehicle {s} to OFFBOARD")
        elif self.now_s - self._phase_since_s > PHASE_TIMEOUT_S:
            self.abort("the take-off did not reach every start")

    def _offboard(self, out) -> None:
        self._stream(out)
        if not self._requests:
            self._enter(Phase.PLAN)

    def _plan(self, out) -> None:
        self._stream(out)
        t = self.flight_time()
        arrival_t = self.program.flight_time(self.plan.makespan + HOLD_AT_TARGETS_S)
        if not self.result.arrival_error_m and t >= arrival_t:
            self.result.arrival_error_m = [float(np.linalg.norm(self.vehicles[s].position - self.plan.end(k)))
                                           for k, s in enumerate(self.system_ids)]
        if any(not self.vehicles[s].offboard for s in self.system_ids):
            left = [s for s in self.system_ids if not self.vehicles[s].offboard]
            self.abort(f"vehicles {left} left OFFBOARD")
        elif t >= self.program.duration + SETTLE_AFTER_S:
            self._enter(Phase.LAND)
            for s in self.system_ids:
                self._request(s, [self._command(s, M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0)],
                              lambda v=self.vehicles[s]: not v.armed or (v.main_mode, v.sub_mode) == (PX4_AUTO, PX4_LAND),
                              f"vehicle {s} to LAND")

    def _land(self, out) -> None:
        if all(not v.armed for v in self.vehicles.values()):
            self._enter(Phase.RESTORE)
            for s, v in self.vehicles.items():
                self._request(s, [self._param_set(s, v.tf_pos_original)],
                              lambda v=v: abs(v.tf_pos - v.tf_pos_original) < 1e-6, "REF_TF_POS restored")
        elif self.now_s - self._phase_since_s > PHASE_TIMEOUT_S:
            self.abort("the landing did not end with every vehicle disarmed")

    def _restore(self, out) -> None:
        if not self._requests:
            self._enter(Phase.DONE)

    # ----- helpers -----
    def _enter(self, phase: Phase) -> None:
        self.phase, self._phase_since_s = phase, self.now_s

    def _stream(self, out) -> None:
        """The setpoints of the plan's clock, every SETPOINT_PERIOD_S of simulated time."""
        if self.now_s - self._last_setpoint_s < SETPOINT_PERIOD_S - 1e-6:
            return
        self._last_setpoint_s = self.now_s
        t = self.flight_time()
        time_ms = int(self.now_s * 1000) & 0xFFFFFFFF
        for k, s in enumerate(self.system_ids):
            p, vel = (enu_to_ned(a) for a in self.program.setpoint(k, t))
            out.append((s, M.MAVLink_set_position_target_local_ned_message(
                time_ms, s, 1, M.MAV_FRAME_LOCAL_NED, TYPE_MASK_POSITION_VELOCITY, *p, *vel, 0, 0, 0, 0, 0)))

    def _check_proximity(self) -> None:
        """HOLD all when two estimates are closer than ds - margin; the least distance while the plan flies."""
        if self.phase not in (Phase.TAKEOFF, Phase.OFFBOARD, Phase.PLAN, Phase.LAND):
            return
        views = [self.vehicles[s] for s in self.system_ids]
        if len(views) < 2 or any(v.position is None for v in views):
            return
        positions = np.array([v.position for v in views])
        i, j = np.triu_indices(len(views), 1)
        d = np.linalg.norm(positions[i] - positions[j], axis=1)
        k = int(np.argmin(d))
        pair = (self.system_ids[i[k]], self.system_ids[j[k]])
        if self.phase in (Phase.OFFBOARD, Phase.PLAN) and d[k] < self.result.min_estimated_distance_m:
            self.result.min_estimated_distance_m, self.result.min_estimated_pair = float(d[k]), pair
            self.result.min_estimated_t_s = self.program.plan_time(self.flight_time())
        if d[k] < self.ds - self.margin:
            self.abort(f"vehicles {pair[0]} and {pair[1]} estimated {d[k]:.3f} m apart, below ds - margin "
                       f"({self.ds - self.margin:.3f} m): every vehicle to HOLD")

    def _request(self, system_id: int, messages: list, done, what: str) -> None:
        self._requests.append(_Request([(system_id, m) for m in messages], done, what))

    def _send_requests(self, out) -> None:
        now = self.now_s if self.now_s is not None else -math.inf
        pending = []
        for r in self._requests:
            if r.done():
                continue
            if now - r.sent_s >= RETRY_S:
                if r.tries >= MAX_TRIES:
                    if self.phase is not Phase.ABORTED:
                        denial = self.vehicles[r.messages[0][0]].denial
                        self.abort(f"{r.what}: no effect after {MAX_TRIES} tries" + (f" ({denial})" if denial else ""))
                        return self._send_requests(out)
                    continue
                r.sent_s, r.tries = now, r.tries + 1
                out.extend(r.messages)
            pending.append(r)
        self._requests = pending

    @staticmethod
    def _command(system_id: int, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        return M.MAVLink_command_long_message(system_id, 1, command, 0, *p)

    def _mode_command(self, system_id: int, main: int, sub: int):
        return self._command(system_id, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    @staticmethod
    def _param_set(system_id: int, value: float):
        return M.MAVLink_param_set_message(system_id, 1, PARAM, value, M.MAV_PARAM_TYPE_REAL32)
