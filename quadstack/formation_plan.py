"""`quadstack formation plan`: plan one formation change and print its summary as one JSON line."""

import json
import math
import sys
from pathlib import Path

from formation.capt import plan_capt
from formation.instance import Instance, obstacle_instance, scattered_instance
from formation.plan import PlanRefused
from formation.planner import PlannerOptions, plan_formation, warm_up


def instance_from_args(args) -> Instance:
    """The instance file, or the seeded family: the first example, or the second with malfunctioning vehicles."""
    if args.instance:
        return Instance.load(Path(args.instance))
    if args.malfunctioning:
        return obstacle_instance(args.vehicles, args.malfunctioning, args.seed)
    return scattered_instance(args.vehicles, args.seed)


def options_from_args(args) -> PlannerOptions:
    return PlannerOptions(routes_per_start=args.routes_per_start, node_budget=args.node_budget,
                          clique_total_s=args.clique_total if args.clique_total is not None else math.inf,
                          clique_idle_s=args.clique_idle if args.clique_idle is not None else math.inf,
                          virtual_radius=None if args.no_virtual_targets else args.virtual_radius)


def run(args) -> int:
    """Exit status 0: a safe plan that takes every vehicle to a target; 1: CAPT's plan is unsafe; 2: refused."""
    instance = instance_from_args(args)
    load_s = warm_up()
    try:
        plan = plan_capt(instance) if args.planner == "capt" else plan_formation(instance, options_from_args(args))
    except PlanRefused as refusal:
        print(json.dumps({"planner": args.planner, "vehicles": len(instance.starts), "refused": refusal.reason,
                          "pair": refusal.pair}))
        return 2
    print(json.dumps({**plan.summary(), "kernel_load_s": load_s}))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(plan.to_json()) + "\n")
    if args.plot:
        from formation.figures import write_figures

        radius = None if args.no_virtual_targets or args.planner == "capt" else args.virtual_radius
        paths = write_figures(plan, Path(args.plot), radius)
        print(f"plots: {len(paths)} PNG files in {Path(args.plot).resolve()}", file=sys.stderr)
    return 0 if plan.validation.ok else 1
