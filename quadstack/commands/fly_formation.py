"""`quadstack fly formation`: the command line of quadstack/fleet_flight.py (imported only when it runs)."""

import json
import sys
from pathlib import Path


def add_arguments(parser) -> None:
    """The arguments `fly formation` adds to `fly`'s (--seed, --json and --log are shared; --log is a directory)."""
    group = parser.add_argument_group("fly formation")
    group.add_argument("--vehicles", type=int, default=10, help="vehicles in the room (default 10)")
    group.add_argument("--ds", type=float, help="safety distance, m (default: the demo's, at which rotors cannot "
                                                "touch; 0.45: the thesis's)")
    group.add_argument("--v-max", type=float, help="the plan's speed limit, m/s (default: one the vehicles track)")
    group.add_argument("--clearance", type=float,
                       help="rotor discs closer than this are a near-collision, m (default 0.05)")


def run(args) -> int:
    """One JSON line. Exit status 0: every vehicle took off, arrived within 10 cm and landed, and no rotor discs
    came within the clearance; 1 otherwise; 2: no instance or no plan."""
    from formation.plan import PlanRefused
    from quadstack.commands.arguments import gust_seed
    from quadstack.fleet_flight import DEFAULT_CLEARANCE_M, fly_formation
    from quadstack.formation_instance import DEMO_DS, FLIGHT_V_MAX, room_instance

    if args.param:
        print("quadstack fly formation: --param is the pentagon's", file=sys.stderr)
        return 2
    clearance = DEFAULT_CLEARANCE_M if args.clearance is None else args.clearance
    if args.vehicles < 1 or not clearance >= 0:
        print("quadstack fly formation: --vehicles must be at least 1 and --clearance non-negative", file=sys.stderr)
        return 2
    try:
        instance = room_instance(args.vehicles, args.seed, DEMO_DS if args.ds is None else args.ds,
                                 FLIGHT_V_MAX if args.v_max is None else args.v_max)
        flight = fly_formation(instance, args.seed, clearance, Path(args.log) if args.log else None,
                               gust_seed=gust_seed(args))
    except (ValueError, PlanRefused) as err:
        print(json.dumps({"vehicles": args.vehicles, "refused": str(err)}))
        return 2
    except RuntimeError as err:  # a vehicle refused what the flight asked of it
        print(json.dumps({"vehicles": args.vehicles, "failed": str(err)}))
        return 1
    result = flight.metrics()
    if args.plot:
        from formation.figures import write_figures, write_flown_distance_figure
        from formation.setpoints import HOLD_AT_TARGETS_S

        write_figures(flight.plan, Path(args.plot))
        write_flown_distance_figure(flight.plan, flight.flown, HOLD_AT_TARGETS_S, "true", Path(args.plot))
    line = json.dumps(result)
    print(line)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(line + "\n")
    ok = result["took_off"] and result["all_arrived"] and result["landed"] and not result["near_collisions"]
    return 0 if ok else 1
