"""`quadstack compare controllers`: backstepping against the mu controllers on the same seeds (and gusts), one JSON
line per controller of medians and worst values over the seeds (quadstack/controller_comparison.py)."""

import argparse
import json
import sys
from pathlib import Path


def seed_list(text: str) -> list[int]:
    """An argparse type: seeds as '1-10', '3', '1,4,7' or '1-3,8' (non-negative, each once, in order given)."""
    seeds: list[int] = []
    for part in text.split(","):
        first, dash, last = part.strip().partition("-")
        if not (first.isascii() and first.isdigit()) or (dash and not (last.isascii() and last.isdigit())):
            raise argparse.ArgumentTypeError(f"{text!r} is not a seed list like 1-10 or 1,4,7")
        lo, hi = int(first), int(last) if dash else int(first)
        if hi < lo:
            raise argparse.ArgumentTypeError(f"{part!r}: the range runs backwards")
        seeds += [s for s in range(lo, hi + 1) if s not in seeds]
    return seeds


def add_arguments(parser) -> None:
    parser.add_argument("what", choices=["controllers"])
    parser.add_argument("--seeds", type=seed_list, default=seed_list("1-10"), metavar="LIST",
                        help="seeds to fly, e.g. 1-10 (default) or 1,4,7")
    parser.add_argument("--gusts", action="store_true",
                        help="fly the pentagons in indoor airflow (sim/gusts.py, the flight's seed): every controller "
                             "meets the same gusts; the hover yaw steps stay in still air")
    parser.add_argument("--json", metavar="FILE", help="also write the JSON lines to FILE")
    parser.add_argument("--plot", metavar="DIR",
                        help="write the figures (paths from above, torques, corner drift; the first seed's flights)")


def run(args) -> int:
    from quadstack.controller_comparison import fly_controllers, summary_rows

    plotted = {}

    def keep(controller, seed, flight):
        if args.plot and seed == args.seeds[0]:
            plotted[controller] = flight

    def progress(line):
        print(line, file=sys.stderr, flush=True)

    runs = fly_controllers(args.seeds, args.gusts, keep, progress)
    lines = [json.dumps(row) for row in summary_rows(runs, args.seeds, args.gusts)]
    print("\n".join(lines))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text("\n".join(lines) + "\n")
    if args.plot:
        from quadstack.comparison_plots import write_comparison_plots

        drift = {name: [m["yaw_turn_drift_max_m"] for m in run.pentagon] for name, run in runs.items()}
        paths = write_comparison_plots(plotted, drift, args.seeds, Path(args.plot))
        print(f"plots: {len(paths)} PNG files in {Path(args.plot).resolve()}", file=sys.stderr)
    complete = all(m["waypoints_reached"] == m["waypoints_total"] and m["landed"]
                   for run in runs.values() for m in run.pentagon)
    return 0 if complete else 1
