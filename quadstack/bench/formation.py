"""`quadstack bench formation`: the planner and CAPT on seeded instances of the thesis's first example.

One JSON line per group size: medians over the seeds of the planning time (and of each phase's adjacency and
clique times, as Table 4.4), the validator's worst minimum distance, whether every seed reached its targets,
the step counts, and the same for CAPT; for 25 vehicles, the clique search against networkx's
`max_weight_clique` on the first step's dual graphs (networkx is a test dependency; without it, None).
"""

import json
import math
import multiprocessing
import statistics
import time

import numpy as np

from formation.capt import plan_capt
from formation.clique import bitset_from_dense, max_clique
from formation.instance import scattered_instance
from formation.planner import plan_formation, route_labels, warm_up
from quadstack.commands.arguments import vehicle_counts

#: Seeds per group size.
SEEDS = {25: range(10), 50: range(10), 100: range(5)}
#: Graphs compared with networkx, and how long networkx may take on one (s).
NETWORKX_SEEDS = range(3)
NETWORKX_TIMEOUT_S = 300.0


def _networkx_clique_size(adjacency: np.ndarray, queue) -> None:
    import networkx as nx

    graph = nx.from_numpy_array(adjacency.astype(np.uint8))
    started = time.perf_counter()
    clique, _ = nx.max_weight_clique(graph, weight=None)
    queue.put((len(clique), time.perf_counter() - started))


def _networkx_time(adjacency: np.ndarray) -> tuple[int | None, float]:
    """networkx's clique size and time (s) on the graph; (None, timeout) when it does not finish in time."""
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    worker = context.Process(target=_networkx_clique_size, args=(adjacency, queue))
    worker.start()
    worker.join(NETWORKX_TIMEOUT_S)
    if worker.is_alive():
        worker.kill()
        worker.join()
        return None, NETWORKX_TIMEOUT_S
    return queue.get()


def _clique_comparison() -> dict | None:
    """The first step's dual graphs of N = 25, no limits: networkx against this search as the planner runs it
    (route lengths, one route per start and per target as a bound) and as plain MaxCliqueDyn (no groups)."""
    try:
        import networkx  # noqa: F401
    except ImportError:
        return None
    rows = []
    for seed in NETWORKX_SEEDS:
        step = plan_formation(scattered_instance(25, seed)).steps[0]
        bits = bitset_from_dense(step.graph)
        times = {}
        for name, lengths, groups in (("planner", step.lengths, route_labels(step.groups)),
                                      ("plain", np.ones(len(step.graph)), None)):
            best = math.inf
            for _ in range(3):
                started = time.perf_counter()
                found = max_clique(bits, lengths, groups)
                best = min(best, time.perf_counter() - started)
            times[name] = (best, len(found.vertices), found.nodes)
        size, nx_s = _networkx_time(step.graph)
        rows.append({"seed": seed, "routes": len(step.graph), "planner_s": times["planner"][0],
                     "planner_size": times["planner"][1], "planner_nodes": times["planner"][2],
                     "plain_s": times["plain"][0], "plain_size": times["plain"][1], "plain_nodes": times["plain"][2],
                     "networkx_s": nx_s, "networkx_size": size, "networkx_finished": size is not None})
    finished = [r for r in rows if r["networkx_finished"]]
    return {"median": statistics.median(r["networkx_s"] / r["planner_s"] for r in rows),
            "min": min(r["networkx_s"] / r["planner_s"] for r in rows),
            "plain_median": statistics.median(r["networkx_s"] / r["plain_s"] for r in rows),
            "same_size": all(r["planner_size"] == r["plain_size"] == r["networkx_size"] for r in finished),
            "graphs": rows}


def _phase_times(plans, phase: str, field: str) -> float:
    return statistics.median(sum(getattr(s, field) for s in p.steps if s.phase == phase) for p in plans)


def measure(vehicles: int) -> dict:
    """The line for one group size."""
    seeds = SEEDS.get(vehicles, range(5))
    instances = [scattered_instance(vehicles, seed) for seed in seeds]
    warm_up()
    plans = [plan_formation(inst) for inst in instances]
    capts = [plan_capt(inst) for inst in instances]
    phases = {phase: {"adjacency_s": _phase_times(plans, phase, "adjacency_s"),
                      "clique_s": _phase_times(plans, phase, "clique_s"),
                      "seeds_with_phase": sum(any(s.phase == phase for s in p.steps) for p in plans)}
              for phase in ("direct", "correction", "trapped")}
    return {
        "vehicles": vehicles, "ds_m": instances[0].ds, "seeds": len(plans),
        "planning_s": statistics.median(p.planning_s for p in plans),
        "planning_max_s": max(p.planning_s for p in plans),
        "validation_s": statistics.median(p.validation_s for p in plans),
        "clique_limited_steps": sum(s.clique_limited for p in plans for s in p.steps),
        "first_step_s": statistics.median(p.steps[0].adjacency_s + p.steps[0].clique_s for p in plans),
        "phases": phases,
        "min_distance_m": min(p.validation.min_distance_m for p in plans),
        "all_reached": all(p.validation.all_reached for p in plans),
        "safe": all(p.validation.ok for p in plans),
        "steps": [len(p.steps) for p in plans],
        "first_clique": [p.steps[0].clique_size for p in plans],
        "makespan_s": statistics.median(p.makespan for p in plans),
        "path_length_m": statistics.median(p.path_length for p in plans),
        "clique_speedup_vs_networkx": _clique_comparison() if vehicles == 25 else None,
        "capt": {"planning_s": statistics.median(c.planning_s for c in capts),
                 "min_distance_m": min(c.validation.min_distance_m for c in capts),
                 "all_reached": all(c.validation.all_reached for c in capts),
                 "safe": all(c.validation.ok for c in capts),
                 "steps": [len(c.steps) for c in capts],
                 "makespan_s": statistics.median(c.makespan for c in capts),
                 "path_length_m": statistics.median(c.path_length for c in capts)},
    }


def add_arguments(parser) -> None:
    parser.add_argument("--vehicles", type=vehicle_counts, default=(25,),
                        help="group sizes, e.g. 25,50,100 (default 25)")


def run(args) -> int:
    for vehicles in args.vehicles:
        print(json.dumps(measure(vehicles)), flush=True)
    return 0
