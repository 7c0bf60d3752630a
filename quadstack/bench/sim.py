"""`quadstack bench sim`: real-time factor of the full stack (physics, sensors, both EKFs, controller,
guidance) flying headless, N vehicles in one process, in lockstep."""

import json
import time

import numpy as np

from flightstack.mission import Pentagon
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepVehicle, compile_kernels

SETTLE_S = 2.0  # s on the ground before take-off, as the pentagon flight does (shorter)


def measure(vehicles: int = 1, sim_seconds: float = 60.0, seed: int = 1) -> dict:
    """Fly N independent vehicles (seeds seed..seed+N-1) through take-off and the pentagon's first legs."""
    fleet = [LockstepVehicle(np.random.SeedSequence([seed, k])) for k in range(vehicles)]
    compile_kernels()
    items = Pentagon().items((0.0, 0.0), 1.0)
    settle = int(SETTLE_S * 1e9 / CONTROL_PERIOD_NS)
    steps = int(sim_seconds * 1e9 / CONTROL_PERIOD_NS)
    wall = time.perf_counter()
    for k in range(steps):
        if k == settle:
            for v in fleet:
                v.stack.start_mission(items)
        for v in fleet:
            v.step()
    wall = time.perf_counter() - wall
    airborne = sum(1 for v in fleet if v.world.state[2] > 0.5)  # m: the take-off climbs to 1.08 m
    return {
        "bench": "sim",
        "vehicles": vehicles,
        "sim_seconds": sim_seconds,
        "wall_seconds": round(wall, 3),
        "realtime_factor": round(sim_seconds / wall, 1),
        "vehicle_steps_per_second": round(vehicles * steps / wall),
        "airborne_at_end": airborne,
    }


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=int, default=1, help="vehicles (default 1)")
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds (default 60)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the first vehicle's flight (default 1)")


def run(args) -> int:
    print(json.dumps(measure(args.vehicles, args.seconds, args.seed)))
    return 0
