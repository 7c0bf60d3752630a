"""`quadstack bench stack`: the flight stack's cost per vehicle-step, N vehicles in one FleetStack stepped by one
compiled call per period, against N lone FlightStacks stepped one after the other, on inputs recorded from one
vehicle's pentagon flight (open loop: the same samples for every row, the world is not in the measurement); and
the split of the fleet's step into its kernels: the estimator (periods with and without a pose), the navigator and
the control (prefilter and cascades)."""

import json
import os
import time

import numpy as np
from numba import njit

from flightstack.fleet import FLEET_INPUTS, FleetStack, row_control, row_navigate, row_sense
from flightstack.mission import Pentagon
from flightstack.onboard import FlightStack
from quadstack.commands.arguments import vehicle_counts
from quadstack.lockstep import LockstepVehicle, compile_kernels

SETTLE_STEPS = 200  # on the ground before the mission starts (2 s)
#: The measurement's length: at least this many vehicle-steps (and at least MIN_STEPS periods) per size.
VEHICLE_STEPS = 200_000
MIN_STEPS = 300


def record(steps: int, seed: int = 1) -> np.ndarray:
    """The FLEET_INPUTS rows (steps, FLEET_INPUTS.size) of a lone vehicle flying the pentagon from SETTLE_STEPS."""
    v = LockstepVehicle(np.random.SeedSequence([seed, 0]))
    rows = np.zeros((steps, FLEET_INPUTS.size))
    for k in range(steps):
        if k == SETTLE_STEPS:
            v.stack.start_mission(Pentagon().items((0.0, 0.0), 1.0))
        v.step()
        rows[k] = v.fleet.stacks.inputs[v.row]  # what the step fed the flight stack
    return rows


def fleet_cost(vehicles: int, recorded: np.ndarray) -> tuple[float, float]:
    """Seconds per vehicle-step of FleetStack.step() for `vehicles` rows on the recorded inputs: wall, and the
    process's CPU time (what a shared machine's load does not inflate as much)."""
    fleet = FleetStack(vehicles)
    stacks = [FlightStack(None, fleet) for _ in range(vehicles)]
    items = Pentagon().items((0.0, 0.0), 1.0)
    wall, cpu = time.perf_counter(), time.process_time()
    for k, row in enumerate(recorded):
        if k == SETTLE_STEPS:
            for s in stacks:
                s.start_mission(items)
        fleet.inputs[:] = row
        fleet.step()
    steps = vehicles * len(recorded)
    return (time.perf_counter() - wall) / steps, (time.process_time() - cpu) / steps


@njit(cache=True)
def _sense_rows(inputs, volts, rows, flying):
    """row_sense on every row; flying[i]: whether row i navigates and controls this period."""
    for i in range(rows.shape[0]):
        flying[i] = row_sense(inputs[i], volts[i], rows[i])[1]


@njit(cache=True)
def _navigate_rows(rows, pool, flying, dt):
    for i in range(rows.shape[0]):
        if flying[i]:
            row_navigate(rows[i], pool, dt)


@njit(cache=True)
def _control_rows(inputs, volts, rows, flying, dt):
    for i in range(rows.shape[0]):
        if flying[i]:
            row_control(inputs[i], volts[i], rows[i], dt)


def kernel_cost(vehicles: int, recorded: np.ndarray) -> dict[str, float]:
    """CPU microseconds per call of each kernel of the fleet's step, `vehicles` rows flying the recorded inputs:
    the three phases of the step (flightstack.fleet's row_sense, row_navigate, row_control) each run over all
    rows by its own loop and timed apart, which steps the rows as FleetStack.step does (the backstepping
    pentagon raises no event but the disarm on landing, which changes no row). The estimator's cost is
    row_sense's, split into the periods without and with a pose; the navigator's and the control's are per row
    that ran them. The timer's own cost (about 1 us per period) is in every figure: read them at 25 rows and up."""
    fleet = FleetStack(vehicles)
    stacks = [FlightStack(None, fleet) for _ in range(vehicles)]
    items = Pentagon().items((0.0, 0.0), 1.0)
    flying = np.zeros(vehicles, dtype=np.bool_)
    cpu = {"sense_no_pose": 0.0, "sense_pose": 0.0, "navigate": 0.0, "control": 0.0}
    calls = dict.fromkeys(cpu, 0)
    for k, row in enumerate(recorded):
        if k == SETTLE_STEPS:
            for s in stacks:
                s.start_mission(items)
        fleet.inputs[:] = row
        sense = "sense_pose" if row[FLEET_INPUTS.start("has_pose")] == 1.0 else "sense_no_pose"
        t0 = time.process_time()
        _sense_rows(fleet.inputs, fleet.volts, fleet.rows, flying)
        t1 = time.process_time()
        _navigate_rows(fleet.rows, fleet.pool, flying, fleet.dt)
        t2 = time.process_time()
        _control_rows(fleet.inputs, fleet.volts, fleet.rows, flying, fleet.dt)
        t3 = time.process_time()
        flown = int(flying.sum())
        for name, seconds, n in ((sense, t1 - t0, vehicles), ("navigate", t2 - t1, flown), ("control", t3 - t2, flown)):
            cpu[name] += seconds
            calls[name] += n
    return {name: round(cpu[name] / calls[name] * 1e6, 2) if calls[name] else None for name in cpu}


def lone_cost(vehicles: int, recorded: np.ndarray) -> tuple[float, float]:
    """Seconds per vehicle-step (wall, CPU) of `vehicles` lone FlightStacks, each stepped through its own API."""
    stacks = [FlightStack() for _ in range(vehicles)]
    items = Pentagon().items((0.0, 0.0), 1.0)
    pose = FLEET_INPUTS.span("pose_position", "pose_attitude")
    wall, cpu = time.perf_counter(), time.process_time()
    for k, row in enumerate(recorded):
        if k == SETTLE_STEPS:
            for s in stacks:
                s.start_mission(items)
        has_pose, has_power = row[FLEET_INPUTS.start("has_pose")], row[FLEET_INPUTS.start("has_power")]
        position, attitude = (row[pose][:3], row[pose][3:]) if has_pose else (None, None)
        for s in stacks:
            if has_power:
                s.power_sample(row[FLEET_INPUTS.start("power_voltage")], row[FLEET_INPUTS.start("power_current")])
            s.step(row[FLEET_INPUTS["gyro"]], row[FLEET_INPUTS["accel"]], row[FLEET_INPUTS["rotor_speeds"]], position,
                   attitude)
    steps = vehicles * len(recorded)
    return (time.perf_counter() - wall) / steps, (time.process_time() - cpu) / steps


def measure(sizes: list[int], seed: int = 1) -> list[dict]:
    """One result per fleet size: microseconds per vehicle-step, fleet and lone, the kernels' split and the load
    average."""
    compile_kernels()
    longest = max(max(MIN_STEPS, VEHICLE_STEPS // n) for n in sizes)
    recorded = record(longest, seed)
    fleet_cost(1, recorded[:MIN_STEPS])  # compiled (or loaded from numba's cache) before timing
    results = []
    for n in sizes:
        steps = recorded[:max(MIN_STEPS, VEHICLE_STEPS // n)]
        (fleet, fleet_cpu), (lone, lone_cpu) = fleet_cost(n, steps), lone_cost(n, steps)
        results.append({"bench": "stack", "vehicles": n, "steps": len(steps),
                        "fleet_us_per_vehicle_step": round(fleet * 1e6, 2),
                        "fleet_cpu_us_per_vehicle_step": round(fleet_cpu * 1e6, 2),
                        "lone_us_per_vehicle_step": round(lone * 1e6, 2),
                        "lone_cpu_us_per_vehicle_step": round(lone_cpu * 1e6, 2),
                        "lone_over_fleet_cpu": round(lone_cpu / fleet_cpu, 2),
                        "fleet_vehicle_steps_per_second": round(1.0 / fleet),
                        "kernel_cpu_us_per_call": kernel_cost(n, steps),
                        "load_average": [round(x, 2) for x in os.getloadavg()]})
    return results


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=vehicle_counts, default=(1, 25, 100, 1000), help="fleet sizes, comma-separated (default "
                                                                    "1,25,100,1000)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the recorded flight (default 1)")


def run(args) -> int:
    for result in measure(list(args.vehicles), args.seed):
        print(json.dumps(result), flush=True)
    return 0
