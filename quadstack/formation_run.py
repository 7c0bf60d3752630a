"""`quadstack formation run`: fly a formation plan over MAVLink, the socket around quadstack/formation_executor.py.

One UDP socket on 127.0.0.1 talks to every vehicle (each answers the address it hears from), one MAVLink
parser per vehicle address, a GCS HEARTBEAT to each vehicle every wall second. Ctrl-C or the wall-clock
timeout puts every vehicle in HOLD before exiting.
"""

import argparse
import json
import socket
import sys
import time
from pathlib import Path

HEARTBEAT_PERIOD_S = 1.0  # wall s
POLL_S = 0.005  # wall s: the longest wait for a datagram between ticks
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
    parser.add_argument("--timeout", type=float, default=900.0, help="wall seconds before giving up (HOLD all)")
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
    """Exit status 0: every vehicle flew the plan, arrived within 10 cm and landed; 1: aborted (every vehicle
    told to HOLD) or arrived farther; 2: bad input, or no plan."""
    from formation.plan import PlanRefused
    from quadstack.formation_executor import DEFAULT_MARGIN_M, FormationExecutor

    try:
        paths, ds, planning_s = _plan_paths(args)
        links = args.connect or [(k, ("127.0.0.1", args.base_port + k)) for k in range(1, len(paths) + 1)]
        if not all(0 < port < 65536 for _, (_, port) in links):
            raise ValueError(f"--base-port {args.base_port}: the vehicles' ports must lie in 1..65535")
        if len(links) != len(paths):
            raise ValueError(f"{len(links)} --connect addresses for a plan of {len(paths)} vehicles")
        executor = FormationExecutor(paths, [k for k, _ in links], ds,
                                     DEFAULT_MARGIN_M if args.margin is None else args.margin)
    except (OSError, KeyError, ValueError, PlanRefused) as err:
        print(f"quadstack formation run: {err}", file=sys.stderr)
        return 2
    started = time.monotonic()
    try:
        fly(executor, dict(links), args.timeout)
    except KeyboardInterrupt:
        print("quadstack formation run: interrupted: every vehicle to HOLD", file=sys.stderr)
    result = {"vehicles": len(paths), **executor.result.as_json(ds), "planning_s": planning_s,
              "margin_m": executor.margin, "wall_seconds": round(time.monotonic() - started, 2)}
    line = json.dumps(result)
    print(line)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(line + "\n")
    return 0 if result["landed"] and result["all_arrived"] and not result["aborted"] else 1


def fly(executor, addresses: dict[int, tuple[str, int]], timeout_s: float) -> None:
    """Run the executor against the vehicles at addresses {system id: (host, port)} until it finishes, or
    timeout_s wall seconds (then HOLD all); a KeyboardInterrupt also puts every vehicle in HOLD, then re-raises."""
    from pymavlink.dialects.v20 import common as M

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(POLL_S)
    encoder = M.MAVLink(None, srcSystem=255, srcComponent=190)
    parsers: dict[tuple[str, int], object] = {}
    last_heartbeat = -float("inf")

    def exchange() -> None:
        nonlocal last_heartbeat
        now = time.monotonic()
        if now - last_heartbeat >= HEARTBEAT_PERIOD_S:
            last_heartbeat = now
            for address in addresses.values():
                sock.sendto(encoder.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(encoder),
                            address)
        try:
            while True:
                data, source = sock.recvfrom(65535)
                parser = parsers.get(source)
                if parser is None:
                    parser = parsers[source] = M.MAVLink(None)
                    parser.robust_parsing = True
                for msg in parser.parse_buffer(data) or []:
                    if msg.get_type() != "BAD_DATA":
                        executor.receive(msg)
                sock.settimeout(0.0)
        except (socket.timeout, BlockingIOError):
            pass
        finally:
            sock.settimeout(POLL_S)
        for system_id, msg in executor.tick():
            sock.sendto(msg.pack(encoder), addresses[system_id])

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
        sock.close()


def _drain(executor, exchange) -> None:
    """After an abort, keep exchanging until every vehicle is seen in HOLD (DRAIN_S wall seconds at most)."""
    end = time.monotonic() + DRAIN_S
    while executor.pending and time.monotonic() < end:
        exchange()
