"""`quadstack fly pentagon|formation`: the pentagon flown headless, its metrics as one JSON line (README's table);
a formation change flown by a group (quadstack/commands/fly_formation.py)."""

import json
import sys
from pathlib import Path

from flightstack.params import ParamError, ParamRegistry
from quadstack.commands import fly_formation
from quadstack.commands.arguments import add_gust_arguments, checked, gust_seed


def _set_param(registry: ParamRegistry, text: str) -> None:
    """Apply one --param NAME=VALUE; ValueError (one line) if it is malformed or the registry refuses it."""
    name, sep, value = text.partition("=")
    if not sep:
        raise ValueError(f"wants NAME=VALUE, got {text!r}")
    try:
        registry.set(name.strip().upper(), float(value))
    except (ParamError, ValueError) as err:
        raise ValueError(f"{text}: {err}") from None


def _registry(assignments: list[str]) -> ParamRegistry:
    registry = ParamRegistry()
    for text in assignments:
        _set_param(registry, text)
    return registry


def add_arguments(parser) -> None:
    parser.add_argument("mission", choices=["pentagon", "formation"])
    parser.add_argument("--seed", type=int, default=1, help="seed of every noise source (default 1)")
    parser.add_argument("--json", metavar="FILE", help="also write the JSON line to FILE")
    parser.add_argument("--plot", metavar="DIR", help="write PNG figures to DIR (pentagon: Figs. 2.10-2.13 and "
                        "estimates; formation: the plan's Figs. 4.14-4.19 and Fig. 4.18 flown)")
    parser.add_argument("--log", metavar="FILE", help="write the on-board flight log (MCAP, logs/topics.py) to FILE")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        type=checked(lambda text: _set_param(ParamRegistry(), text)),
                        help="override a flight-stack parameter (repeatable), e.g. --param BS_POS_A1=1.0")
    add_gust_arguments(parser, "vehicle K of a formation: gusts of [seed, K]; ")
    fly_formation.add_arguments(parser)


def run(args) -> int:
    if args.mission == "formation":
        return fly_formation.run(args)
    from quadstack.pentagon import fly_pentagon, metrics
    from sim.gusts import Gusts

    seed = gust_seed(args)
    gusts = None if seed is None else Gusts(seed)
    flight = fly_pentagon(args.seed, _registry(args.param), log=Path(args.log) if args.log else None, gusts=gusts)
    result = metrics(flight)
    line = json.dumps(result)
    print(line)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(line + "\n")
    if args.plot:
        from quadstack.plots import write_plots

        paths = write_plots(flight, Path(args.plot))
        print(f"plots: {len(paths)} PNG files in {Path(args.plot).resolve()}", file=sys.stderr)
    return 0 if result["waypoints_reached"] == result["waypoints_total"] and result["landed"] else 1
