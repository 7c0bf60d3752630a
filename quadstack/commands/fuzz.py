"""`quadstack fuzz`: hostile datagrams for the vehicle and the positioning service (quadstack/fuzz/)."""

import json
import time
from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("--target", choices=["vehicle", "positioning", "both"], default="both",
                        help="what to fuzz in process (default both)")
    parser.add_argument("--datagrams", type=int, default=100_000, help="datagrams per target (default 100000)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the datagrams (default 1)")
    parser.add_argument("--json", metavar="FILE", help="also write the JSON line to FILE")
    parser.add_argument("--hang", type=float, default=1.0, metavar="S",
                        help="wall seconds after which one input or step counts as a hang (default 1)")
    parser.add_argument("--udp", metavar="HOST:PORT", help="fuzz a running vehicle over UDP instead (loopback only)")
    parser.add_argument("--seconds", type=float, default=60.0, help="with --udp: at most this long (default 60)")
    parser.add_argument("--rate", type=float, default=1000.0, help="with --udp: datagrams per second (default 1000)")
    parser.add_argument("--system-id", type=int, default=1, help="with --udp: the vehicle's system id (default 1)")


def run(args) -> int:
    from quadstack.fuzz import run as fuzz

    start = time.perf_counter()
    if args.udp:
        from quadstack.fuzz.udp import loopback_address

        try:
            address = loopback_address(args.udp)
        except ValueError as err:
            raise SystemExit(f"--udp {args.udp}: {err}")
        try:
            udp = fuzz.fuzz_udp(address, args.datagrams, args.seconds, args.seed, args.system_id, args.rate)
        except RuntimeError as err:
            raise SystemExit(f"quadstack fuzz --udp: {err}")
        result = fuzz.summary(args.seed, {"udp": udp}, time.perf_counter() - start)
    else:
        result = fuzz.run(args.target, args.datagrams, args.seed, args.hang)
    line = json.dumps(result)
    print(line)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(line + "\n")
    return 0 if result["ok"] else 1
