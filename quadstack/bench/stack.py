"""`quadstack bench stack`: the flight stack's cost per vehicle-step, N vehicles in one FleetStack stepped by one
compiled call per period, against N lone FlightStacks stepped one after the other, on inputs recorded from one
vehicle's pentagon flight (open loop: the same samples for every row, the world is not in the measurement)."""

import json
import os
import time

import numpy as np

from flightstack.fleet import FLEET_INPUTS, FleetStack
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
    """One result per fleet size: microseconds per vehicle-step, fleet and lone, and the load average."""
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
