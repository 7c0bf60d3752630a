"""A formation flight over MAVLink judged on the simulation's truth (quadstack/sitl_truth.py): the least true
distance of two vehicles while the plan flew, the largest deviation from the plan, and the true arrival errors.

The executor's program (formation.executor) says where every vehicle should be at each flight time, and its
result when the program's clock started on the vehicles' clock; the truth file says where each really was on
that clock. Positions in K_E (m); vehicle k of the plan is the truth's k-th vehicle (system ids 1..N).
"""

import numpy as np

from formation.executor import HOLD_AT_TARGETS_S, FormationExecutor
from quadstack.sitl_truth import Truth


def truth_metrics(executor: FormationExecutor, truth: Truth) -> dict:
    """The true figures of a flight, as JSON fields; {} when the program never ran or the truth misses it.

    true_min_distance_m: the least true centre distance of two vehicles over the program (every control step),
    with its pair and plan time; max_plan_deviation_m: the largest true distance from the plan's position (at
    the truth's lines, every 0.1 s); distance_bound_m = ds - 2 x that deviation, and whether the minimum held it;
    true_arrival_error_m: true position to target at the end of the hold there."""
    t0 = executor.result.program_t0_s
    if t0 is None:
        return {}
    program, plan = executor.program, executor.plan
    flight_t = truth.t - t0
    inside = (flight_t >= 0.0) & (flight_t <= program.duration)
    if not inside.any() or truth.positions.shape[1] < len(executor.system_ids):
        return {}
    columns = [s - 1 for s in executor.system_ids]
    positions = truth.positions[:, columns]
    deviation = max(float(np.max(np.linalg.norm(positions[k] - program.all_planned(flight_t[k]), axis=1)))
                    for k in np.flatnonzero(inside))
    least = np.where(inside, truth.least, np.inf)
    k = int(np.argmin(least))
    arrival_t = program.flight_time(plan.makespan + HOLD_AT_TARGETS_S)
    at = int(np.argmin(np.abs(flight_t - arrival_t)))
    targets = np.array([plan.end(v) for v in range(len(plan))])
    arrival = np.linalg.norm(positions[at] - targets, axis=1)
    bound = executor.ds - 2.0 * deviation
    return {"true_min_distance_m": round(float(least[k]), 4), "true_min_pair": truth.pairs[k].tolist(),
            "true_min_t_s": round(program.plan_time(float(flight_t[k])), 2),
            "max_plan_deviation_m": round(deviation, 4), "distance_bound_m": round(bound, 4),
            "bound_held": bool(least[k] >= bound),
            "true_arrival_error_m": [round(float(e), 4) for e in arrival],
            "max_true_arrival_error_m": round(float(arrival.max()), 4)}
