"""`quadstack formation run`: fly a formation plan over MAVLink with the executor the ground station flies
(formation/executor.py through groundstation/formation_link.py), on the ground station's link.

The link's one UDP socket on 127.0.0.1 talks to every vehicle at its address (each answers the address it hears
from) and sends each a GCS HEARTBEAT every wall second. Ctrl-C or the wall-clock timeout puts every vehicle in
HOLD before exiting.
"""

import argparse
import gc
import json
import select
import sys
import time
from pathlib import Path

POLL_S = 0.005  # wall s: the longest wait for a datagram between executor steps
#: GC_NOTE: a full garbage collection scans every live object; with the planner's modules loaded it paused this
#: loop for 0.23-0.25 s on the loaded 2-core machine, 0.5 s of a SITL at speed 2: OFB_TIMEOUT, after which the
#: vehicles leave OFFBOARD. Frozen (gc.freeze) before the flight, they are left out of every collection.
DATAGRAMS_PER_STEP = 50  # datagrams read between executor steps: a steady stream does not starve the setpoints
DRAIN_S = 10.0  # wall s to see every vehicle in HOLD after an abort
DEFAULT_BASE_PORT = 14600  # quadstack sitl: vehicle K on 127.0.0.1:(14600 + K)


def _link(text: str) -> tuple[int, tuple[str, int]]:
    """An argparse type: 'K=udp:HOST:PORT' as (K, (host, port))."""
    from quadstack.addresses import vehicle_address

    try:
        return vehicle_address(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_arguments(parser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--plan", metavar="FILE", help="a plan JSON (quadstack formation plan --json, or --save-plan)")
    source.add_argument("--vehicles", type=int, help="plan the room's seeded instance for N vehicles (as fly formation)")
    parser.add_argument("--seed", type=int, default=1, help="with --vehicles: the instance's seed (default 1)")
    parser.add_argument("--ds", type=float, help="with --vehicles: safety distance, m (default: the demo's)")
    parser.add_argument("--v-max", type=float, help="with --vehicles: the plan's speed limit, m/s")
    parser.add_argument("--save-plan", metavar="FILE", help="with --vehicles: also write the plan flown")
    parser.add_argument("--connect", action="append", default=[], metavar="K=udp:HOST:PORT", type=_link,
                        help="plan vehicle k (in the order given) is system id K there (repeatable; default "
                             "K=udp:127.0.0.1:(BASE_PORT + K) for K = 1..N, the SITL's addresses)")
    parser.add_argument("--base-port", type=int, default=DEFAULT_BASE_PORT, help="the SITL's --base-port (14600)")
    parser.add_argument("--margin", type=float, help="HOLD all when two estimates are closer than ds - MARGIN, m "
                                                     "(default 0.15)")
    parser.add_argument("--finish", choices=["land", "hold"], default="land",
                        help="land: fly the plan back and land where the vehicles took off (default); hold: HOLD at "
                             "the targets")
    parser.add_argument("--timeout", type=float, default=900.0, help="wall seconds before giving up (HOLD all)")
    parser.add_argument("--truth", metavar="FILE", help="the SITL's truth file (quadstack sitl --truth FILE): judge "
                                                       "the flight on the vehicles' true positions too")
    parser.add_argument("--json", metavar="FILE", help="also write the JSON line to FILE")


def _plan_paths(args):
    """(paths, ds, planning_s) of the plan file or of the room's seeded instance; ValueError, PlanRefused."""
    if args.plan:
        data = json.loads(Path(args.plan).read_text())
        return [p for p in data["paths"]], float(data["instance"]["ds"]), None
    from formation.planner import plan_formation, warm_up
    from quadstack.formation_instance import DEMO_DS, FLIGHT_V_MAX, room_instance

    instance = room_instance(args.vehicles, args.seed, DEMO_DS if args.ds is None else args.ds,
                             FLIGHT_V_MAX if args.v_max is None else args.v_max)
    warm_up()
    plan = plan_formation(instance)
    if args.save_plan:
        Path(args.save_plan).parent.mkdir(parents=True, exist_ok=True)
        Path(args.save_plan).write_text(json.dumps(plan.to_json()) + "\n")
    return plan.paths(), instance.ds, plan.planning_s


def run(args) -> int:
    """Exit status 0: every vehicle flew the plan, arrived within 10 cm and finished (landed, or in HOLD), and
    with --truth also truly arrived within 10 cm, the true minimum distance holding ds - 2 x the largest
    deviation from the plan; 1: aborted (every vehicle told to HOLD), arrived farther, below that bound or no
    truth to judge it on; 2: bad input, or no plan."""
    from formation.executor import ARRIVAL_TOLERANCE_M, DEFAULT_MARGIN_M, Finish, FormationExecutor
    from formation.plan import PlanRefused

    try:
        paths, ds, planning_s = _plan_paths(args)
        links = args.connect or [(k, ("127.0.0.1", args.base_port + k)) for k in range(1, len(paths) + 1)]
        if not all(0 < port < 65536 for _, (_, port) in links):
            raise ValueError(f"--base-port {args.base_port}: the vehicles' ports must lie in 1..65535")
        if len(links) != len(paths):
            raise ValueError(f"{len(links)} --connect addresses for a plan of {len(paths)} vehicles")
        executor = FormationExecutor(paths, [k for k, _ in links], ds,
                                     DEFAULT_MARGIN_M if args.margin is None else args.margin, Finish(args.finish))
    except (OSError, KeyError, ValueError, PlanRefused) as err:
        print(f"quadstack formation run: {err}", file=sys.stderr)
        return 2
    started = time.monotonic()
    try:
        fly(executor, dict(links), args.timeout)
    except KeyboardInterrupt:
        print("quadstack formation run: interrupted: every vehicle to HOLD", file=sys.stderr)
    result = {"vehicles": len(paths), **executor.result.as_json(ds), "finish": args.finish, "planning_s": planning_s,
              "margin_m": executor.margin, "wall_seconds": round(time.monotonic() - started, 2)}
    ok = result["finished"] and result["all_arrived"] and not result["aborted"]
    if args.truth:
        from quadstack.formation_truth import truth_metrics
        from quadstack.sitl_truth import Truth

        try:
            true = truth_metrics(executor, Truth.read(Path(args.truth)))
        except (OSError, ValueError) as err:
            true = {"truth_error": str(err)}
        result.update(true)
        ok = ok and "bound_held" in true and true["bound_held"] and true["max_true_arrival_error_m"] <= ARRIVAL_TOLERANCE_M
    line = json.dumps(result)
    print(line)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(line + "\n")
    return 0 if ok else 1


def fly(executor, addresses: dict[int, tuple[str, int]], timeout_s: float) -> None:
    """Run the executor against the vehicles at addresses {system id: (host, port)} until it finishes, or
    timeout_s wall seconds (then HOLD all); a KeyboardInterrupt also puts every vehicle in HOLD, then re-raises."""
    from groundstation.formation_link import LinkedFormation
    from groundstation.link import GroundLink

    link = GroundLink(("127.0.0.1", 0))
    for system_id, address in addresses.items():
        link.vehicle(system_id).state.address = address  # talk first: the vehicles answer whoever talks to them
    flight = LinkedFormation(executor, link.vehicles)
    gc.freeze()  # the modules and the plan stay alive: a full collection need not scan them (see GC_NOTE)

    def exchange() -> None:
        select.select([link.sock], [], [], POLL_S)
        now = time.monotonic()
        link.poll(now, DATAGRAMS_PER_STEP)
        flight.step(now)

    try:
        deadline = time.monotonic() + timeout_s
        while not executor.finished and time.monotonic() < deadline:
            exchange()
        if not executor.finished:
            executor.abort(f"not finished within {timeout_s:g} wall seconds")
        _drain(executor, exchange)
    except KeyboardInterrupt:
        executor.abort("interrupted")
        _drain(executor, exchange)
        raise
    finally:
        link.close()


def _drain(executor, exchange) -> None:
    """After an abort, keep exchanging until every vehicle is seen in HOLD (DRAIN_S wall seconds at most)."""
    end = time.monotonic() + DRAIN_S
    while executor.pending and time.monotonic() < end:
        exchange()
