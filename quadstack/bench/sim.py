"""`quadstack bench sim`: real-time factor of the full stack (physics, sensors, both EKFs, controller,
guidance) flying headless, N vehicles in one process, in lockstep: through LockstepFleet (the worlds in one
compiled call), and, in the same run, N LockstepVehicles stepped one by one (the per-vehicle path) for the ratio.

Each fleet size runs in a process of its own (spawned), so that its memory is measured from a clean start.
"""

import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from flightstack.mission import Pentagon
from quadstack.commands.arguments import vehicle_counts
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepFleet, LockstepVehicle, compile_kernels

SETTLE_S = 2.0  # s on the ground before take-off, as the pentagon flight does (shorter)
AIRBORNE_M = 0.5  # m: the take-off climbs to 1.08 m


def _rss_bytes() -> int:
    """This process's resident set size now (Linux /proc)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _fly(start_missions, step, sim_seconds: float) -> tuple[float, float]:
    """Wall and CPU seconds of `step()` for sim_seconds of simulated time; the missions start after SETTLE_S."""
    settle = int(SETTLE_S * 1e9 / CONTROL_PERIOD_NS)
    wall, cpu = time.perf_counter(), time.process_time()
    for k in range(int(sim_seconds * 1e9 / CONTROL_PERIOD_NS)):
        if k == settle:
            start_missions()
        step()
    return time.perf_counter() - wall, time.process_time() - cpu


def _measure_here(vehicles: int, sim_seconds: float, seed: int) -> dict:
    compile_kernels()
    items = Pentagon().items((0.0, 0.0), 1.0)
    steps = int(sim_seconds * 1e9 / CONTROL_PERIOD_NS)

    rss = _rss_bytes()
    fleet = LockstepFleet(vehicles)
    for k in range(vehicles):
        fleet.add(np.random.SeedSequence([seed, k]))  # a SeedSequence is spent by the World it seeds

    def start_fleet():
        for v in fleet.vehicles:
            v.stack.start_mission(items)

    wall, cpu = _fly(start_fleet, fleet.step, sim_seconds)
    memory = (_rss_bytes() - rss) / vehicles
    fleet_states = fleet.worlds.state.copy()
    world_wall = fleet.world_wall_s

    alone = [LockstepVehicle(np.random.SeedSequence([seed, k])) for k in range(vehicles)]

    def start_alone():
        for v in alone:
            v.stack.start_mission(items)

    def step_alone():
        for v in alone:
            v.step()

    alone_wall, alone_cpu = _fly(start_alone, step_alone, sim_seconds)
    alone_states = np.array([v.world.state for v in alone])
    return {
        "bench": "sim",
        "vehicles": vehicles,
        "sim_seconds": sim_seconds,
        "wall_seconds": round(wall, 3),
        "cpu_seconds": round(cpu, 3),
        "realtime_factor": round(sim_seconds / wall, 1),
        "vehicle_steps_per_second": round(vehicles * steps / wall),
        "world_share": round(world_wall / wall, 3),
        "memory_per_vehicle_kb": round(memory / 1024),
        "per_vehicle_wall_seconds": round(alone_wall, 3),
        "per_vehicle_cpu_seconds": round(alone_cpu, 3),
        "per_vehicle_steps_per_second": round(vehicles * steps / alone_wall),
        "per_vehicle_ratio": round(alone_wall / wall, 2),
        "per_vehicle_cpu_ratio": round(alone_cpu / cpu, 2),
        "identical_to_per_vehicle": bool(np.array_equal(fleet_states, alone_states)),
        "airborne_at_end": int(np.count_nonzero(fleet_states[:, 2] > AIRBORNE_M)),
        "load_average": round(os.getloadavg()[0], 1),
    }


def measure(vehicles: int = 1, sim_seconds: float = 60.0, seed: int = 1) -> dict:
    """Fly N independent vehicles (seeds (seed, 0) .. (seed, N-1)) through take-off and the pentagon's first legs,
    as a LockstepFleet and then as N LockstepVehicles, in a fresh process. memory_per_vehicle_kb: the growth of
    that process's resident set from before the fleet is built to the end of its flight, per vehicle;
    per_vehicle_ratio: the per-vehicle path's wall time over the fleet's (per_vehicle_cpu_ratio: CPU time, steadier
    on a busy machine); world_share: the fleet's wall time in FleetWorld.advance (the rest: the flight stacks' FleetStack.step
    and the copy of the samples into their inputs)."""
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(_measure_here, vehicles, sim_seconds, seed).result()


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=vehicle_counts, default=(1,),
                        help="fleet sizes, e.g. 1,25,100,1000 (default 1); one JSON line each")
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds (default 60)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the first vehicle's flight (default 1)")


def run(args) -> int:
    for vehicles in args.vehicles:
        print(json.dumps(measure(vehicles, args.seconds, args.seed)), flush=True)
    return 0
