"""A planned formation change flown headless by N vehicles with their flight stacks (`quadstack fly formation`).

Every vehicle is a LockstepVehicle with its Commander, as in the SITL (vehicle k: system id k + 1, seed
SeedSequence([seed, k + 1]), standing on the SITL's spawn grid), all stepped together in one process. The
flight: the filters settle on the floor, every vehicle takes off straight up to its start, OFFBOARD setpoints
(formation.setpoints: the plan there and back on a smooth common clock, through the prefilter's inverse) fly
the plan, hold HOLD_AT_TARGETS_S at the targets (the arrival error is measured at its end), fly it back, and
every vehicle lands straight down.
The simulator reports rotor discs closer than the clearance (sim.proximity) on stderr and in the flight logs.
"""

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as M

from flightstack.commander import Commander, LandedState, Mode
from formation.instance import Instance
from formation.plan import Plan
from formation.planner import plan_formation, warm_up
from formation.setpoints import FLIGHT_TF_POS, HOLD_AT_TARGETS_S, FlightProgram, there_and_back
from frames.constants import NS
from quadstack.flight_log import FlightLogger, log_level, start_writers
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepFleet, LockstepVehicle, compile_kernels
from quadstack.sitl import spawn_positions
from sim import dynamics
from sim.gusts import Gusts
from sim.proximity import NearCollision, ProximityMonitor
from sim.vehicle_model import QuadrotorParams

GROUND_SETTLE_S = 10.0  # s on the floor, disarmed, for the filters to converge before take-off
START_TOLERANCE_M = 0.05  # every vehicle this close to its start, and
START_STILL_MPS = 0.05  # this slow, before the plan's clock starts
PRE_ROLL_S = 2.0  # s of OFFBOARD setpoints at the starts before the program's clock reaches 0
ARRIVAL_TOLERANCE_M = 0.10  # an arrival error within this counts as arrived
PHASE_TIMEOUT_S = 60.0  # s of simulated time for the take-off and for the landing
DEFAULT_CLEARANCE_M = 0.05  # rotor discs closer than this are a near-collision


@dataclass
class FleetFlight:
    """What a headless formation flight measured; distances in m, times in s (plan clock unless said)."""

    instance: Instance
    plan: Plan
    program_s: float  # flight time of the plan there and back (s)
    arrival_error_m: list[float]
    min_distance_m: float = np.inf  # true centre distance over the plan there and back
    min_distance_t_s: float = 0.0  # plan time
    min_distance_pair: tuple[int, int] = (-1, -1)
    flight_min_distance_m: float = np.inf  # the same from take-off to touch-down
    max_deviation_m: float = 0.0  # true position against the plan's, over the plan there and back
    flown: list[tuple[float, float]] = field(default_factory=list)  # (plan time, least true distance) per step
    near_collisions: list[NearCollision] = field(default_factory=list)
    took_off: bool = False
    landed: bool = False
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0

    def metrics(self) -> dict:
        """The command's JSON line (README: "Flying a formation change")."""
        ds = self.instance.ds
        arrival = self.arrival_error_m
        bound = ds - 2.0 * self.max_deviation_m
        return {
            "vehicles": len(self.instance.starts), "ds_m": ds, "v_max_mps": self.instance.v_max,
            "planning_s": round(self.plan.planning_s, 4), "plan_steps": len(self.plan.steps),
            "makespan_s": round(self.plan.makespan, 3), "program_s": round(self.program_s, 3),
            "arrival_error_m": [round(e, 4) for e in arrival],
            "max_arrival_error_m": round(max(arrival), 4) if arrival else None,
            "all_arrived": bool(arrival) and max(arrival) <= ARRIVAL_TOLERANCE_M,
            "min_distance_m": round(self.min_distance_m, 4), "min_distance_t_s": round(self.min_distance_t_s, 2),
            "min_distance_pair": [i + 1 for i in self.min_distance_pair],
            "flight_min_distance_m": round(self.flight_min_distance_m, 4),
            "max_plan_deviation_m": round(self.max_deviation_m, 4),
            "distance_bound_m": round(bound, 4), "distance_bound_held": bool(self.min_distance_m >= bound),
            "near_collisions": len(self.near_collisions),
            "near_collision_events": [{"pair": [c.i + 1, c.j + 1], "disc_distance_m": round(c.distance_m, 4),
                                       "sim_time_s": round(c.time_ns / NS, 2)} for c in self.near_collisions[:10]],
            "took_off": self.took_off, "landed": self.landed,
            "sim_seconds": round(self.sim_seconds, 2), "wall_seconds": round(self.wall_seconds, 3),
            "realtime_factor": round(self.sim_seconds / self.wall_seconds, 2) if self.wall_seconds > 0 else None,
        }


class Fleet:
    """N vehicles with their commanders on the SITL's spawn grid, stepped together; optional flight logs."""

    def __init__(self, vehicles: int, seed: int, clearance: float, log_dir: Path | None = None,
                 gust_seed: int | None = None):
        """Vehicle k (system id k + 1) is seeded [seed, k + 1] and, with a gust_seed, flies in the gusts of
        [gust_seed, k + 1] (as in the SITL)."""
        p = dynamics.as_params(QuadrotorParams())
        self.lockstep = LockstepFleet(vehicles)
        self.vehicles: list[LockstepVehicle] = []
        self.commanders: list[Commander] = []
        for k, xy in enumerate(spawn_positions(vehicles)):
            vehicle = self.lockstep.add(np.random.SeedSequence([seed, k + 1]),
                                        initial_state=dynamics.initial_state(p, (xy[0], xy[1], None)),
                                        gusts=None if gust_seed is None else Gusts([gust_seed, k + 1]))
            self.vehicles.append(vehicle)
            self.commanders.append(Commander(vehicle.stack))
        self.monitor = ProximityMonitor(clearance)
        self.near_collisions: list[NearCollision] = []
        self.logs: list[FlightLogger] = []
        if log_dir is not None:
            start_writers(vehicles)
            self.logs = [FlightLogger(Path(log_dir) / f"vehicle-{k + 1}.mcap", seed, k + 1, None, v.stack.params,
                                      v.time_ns) for k, v in enumerate(self.vehicles)]

    @property
    def time_ns(self) -> int:
        return self.vehicles[0].time_ns

    def positions(self) -> np.ndarray:
        """True positions (N x 3, m)."""
        return np.array([v.world.state[dynamics.POS] for v in self.vehicles])

    def speeds(self) -> np.ndarray:
        """True speeds (N,, m/s)."""
        return np.linalg.norm(np.array([v.world.state[dynamics.VEL] for v in self.vehicles]), axis=1)

    def step(self) -> None:
        """One control period of every vehicle (one LockstepFleet step), their commanders and logs, then the
        near-collision check on the new states."""
        self.lockstep.step()
        for k, (v, c) in enumerate(zip(self.vehicles, self.commanders)):
            if v.last_pose_ns is not None:
                c.pose_received(v.last_pose_ns)
            c.update(v.time_ns)
            if self.logs:
                log = self.logs[k]
                log.step(v)
                log.status(c.mode.value, c.armed, c.landed_state.name, c.failsafe)
                for notice in c.notices:
                    log.log_line(log_level(notice.severity), notice.text)
            c.notices.clear()
        for event in self.monitor.check([v.world.state for v in self.vehicles], self.time_ns):
            self.near_collisions.append(event)
            text = (f"near-collision: rotor discs of vehicles {event.i + 1} and {event.j + 1} "
                    f"{event.distance_m:.3f} m apart (clearance {self.monitor.clearance} m)")
            print(f"t={event.time_ns / NS:.2f} s {text}", file=sys.stderr, flush=True)
            for k in (event.i, event.j):
                if self.logs:
                    self.logs[k].log_line(log_level(M.MAV_SEVERITY_WARNING), text)

    def close(self) -> None:
        for log in self.logs:
            log.close()


def fly_formation(instance: Instance, seed: int, clearance: float = DEFAULT_CLEARANCE_M,
                  log_dir: Path | None = None, tf_pos: float = FLIGHT_TF_POS, gust_seed: int | None = None) -> FleetFlight:
    """Plan the instance (vehicle k starts above spawn point k), fly it there and back with REF_TF_POS = tf_pos
    (s), land; see the module. gust_seed: fly in the gusts of [gust_seed, k + 1] (sim/gusts.py); None: still air."""
    compile_kernels()
    warm_up()
    plan = plan_formation(instance)
    fleet = Fleet(len(instance.starts), seed, clearance, log_dir, gust_seed)
    for v in fleet.vehicles:
        v.stack.params.set("REF_TF_POS", tf_pos)
    program = FlightProgram(there_and_back(plan.paths(), HOLD_AT_TARGETS_S), tf_pos)
    flight = FleetFlight(instance, plan, program.duration, [])
    period = CONTROL_PERIOD_NS / NS
    wall = time.perf_counter()
    try:
        _settle_and_take_off(fleet, instance, flight)
        if flight.took_off:
            _fly_program(fleet, plan, program, flight, period)
            _land(fleet, flight)
    finally:
        flight.sim_seconds = fleet.time_ns / NS
        flight.near_collisions = fleet.near_collisions
        fleet.close()
    flight.wall_seconds = time.perf_counter() - wall
    return flight


def _steps(seconds: float) -> int:
    return int(round(seconds * NS / CONTROL_PERIOD_NS))


def _track_flight_distance(fleet: Fleet, flight: FleetFlight) -> None:
    d = _pairwise(fleet.positions())
    flight.flight_min_distance_m = min(flight.flight_min_distance_m, float(d.min()))


def _pairwise(positions: np.ndarray) -> np.ndarray:
    """Distances (m) of every pair i < j, flattened in np.triu_indices order."""
    i, j = np.triu_indices(len(positions), 1)
    return np.linalg.norm(positions[i] - positions[j], axis=1)


def _settle_and_take_off(fleet: Fleet, instance: Instance, flight: FleetFlight) -> None:
    """On the floor for GROUND_SETTLE_S, then every vehicle climbs to its start's height; took_off when all
    hover within START_TOLERANCE_M of their starts before PHASE_TIMEOUT_S."""
    for _ in range(_steps(GROUND_SETTLE_S)):
        fleet.step()
    for k, c in enumerate(fleet.commanders):
        verdict = c.takeoff(float(instance.starts[k, 2] - c.stack.estimate.position[2]))
        if not verdict.accepted:
            raise RuntimeError(f"vehicle {k + 1} refused the take-off: {verdict.reason}")
    for _ in range(_steps(PHASE_TIMEOUT_S)):
        fleet.step()
        _track_flight_distance(fleet, flight)
        if all(c.mode is Mode.HOLD for c in fleet.commanders):
            height_error = np.abs(fleet.positions()[:, 2] - instance.starts[:, 2])
            if np.all(height_error < START_TOLERANCE_M) and np.all(fleet.speeds() < START_STILL_MPS):
                flight.took_off = True
                return


def _fly_program(fleet: Fleet, plan: Plan, program: FlightProgram, flight: FleetFlight, period: float) -> None:
    """OFFBOARD from PRE_ROLL_S before the program's 0 to PRE_ROLL_S after its end (flight time t); the metrics."""
    n = len(fleet.vehicles)
    pair_i, pair_j = np.triu_indices(n, 1)
    t = -PRE_ROLL_S
    arrival_t = program.flight_time(plan.makespan + HOLD_AT_TARGETS_S)  # the hold's end, the return's start
    end_t = program.duration + PRE_ROLL_S
    started = False
    while t <= end_t:
        positions, velocities = program.all_setpoints(t)
        for c, p, v in zip(fleet.commanders, positions, velocities):
            verdict = c.offboard_setpoint(p, v)
            if not verdict.accepted:
                raise RuntimeError(f"offboard setpoint refused: {verdict.reason}")
        if not started:
            for k, c in enumerate(fleet.commanders):
                verdict = c.start_offboard()
                if not verdict.accepted:
                    raise RuntimeError(f"vehicle {k + 1} refused OFFBOARD: {verdict.reason}")
            started = True
        fleet.step()
        t += period
        true = fleet.positions()
        d = np.linalg.norm(true[pair_i] - true[pair_j], axis=1)
        k = int(np.argmin(d))
        if d[k] < flight.min_distance_m:
            flight.min_distance_m, flight.min_distance_t_s = float(d[k]), program.plan_time(t)
            flight.min_distance_pair = (int(pair_i[k]), int(pair_j[k]))
        flight.flight_min_distance_m = min(flight.flight_min_distance_m, float(d[k]))
        if 0.0 <= t <= program.duration:
            deviation = np.linalg.norm(true - program.all_planned(t), axis=1)
            flight.max_deviation_m = max(flight.max_deviation_m, float(deviation.max()))
            flight.flown.append((program.plan_time(t), float(d[k])))
        if not flight.arrival_error_m and t >= arrival_t:
            targets = np.array([p[-1, 1:] for p in plan.paths()])
            flight.arrival_error_m = [float(e) for e in np.linalg.norm(true - targets, axis=1)]


def _land(fleet: Fleet, flight: FleetFlight) -> None:
    """Every vehicle lands straight down; landed when all are disarmed on the floor before PHASE_TIMEOUT_S."""
    for k, c in enumerate(fleet.commanders):
        verdict = c.land()
        if not verdict.accepted:
            raise RuntimeError(f"vehicle {k + 1} refused to land: {verdict.reason}")
    for _ in range(_steps(PHASE_TIMEOUT_S)):
        fleet.step()
        _track_flight_distance(fleet, flight)
        if all(not c.armed and c.landed_state is LandedState.ON_GROUND for c in fleet.commanders):
            flight.landed = True
            return
