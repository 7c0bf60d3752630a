"""CAPT (Turpin, Michael and Kumar 2014), the baseline: one synchronised straight-line step.

The assignment minimises the sum of squared distances (Hungarian, `scipy.optimize.linear_sum_assignment`);
every vehicle then flies x_i(t) = (1 - t/t_f) S_i + (t/t_f) T_phi(i) with t_f = longest route / v_max. Its
guarantee needs start and target spacings above sqrt(2) ds and ignores malfunctioning vehicles and obstacles;
the plan is run through the same validator, and returned with its report whether safe or not.
"""

import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from formation.instance import Instance
from formation.plan import Motion, Plan, Step
from formation.validate import validate


def plan_capt(instance: Instance) -> Plan:
    """CAPT's plan for the instance's working vehicles; plan.validation tells whether it is safe."""
    started = time.perf_counter()
    movers = instance.movers
    starts = instance.starts[movers]
    diff = starts[:, None, :] - instance.targets[None, :, :]
    rows, cols = linear_sum_assignment(np.einsum("ijk,ijk->ij", diff, diff))
    assignment = np.full(len(instance.starts), -1, dtype=np.int64)
    assignment[movers[rows]] = cols
    motions = [Motion(int(movers[r]), np.array([0.0, 1.0]), np.vstack([starts[r], instance.targets[c]]))
               for r, c in zip(rows, cols)]
    duration = max(m.length for m in motions) / instance.v_max
    elapsed = time.perf_counter() - started
    step = Step("capt", 1, 0.0, duration, motions, [m.points for m in motions], len(motions), 0.0, elapsed, 0, False)
    plan = Plan(instance, [step], assignment, "capt", planning_s=elapsed)
    checked = time.perf_counter()
    plan.validation = validate(instance, plan.paths(), assignment)
    plan.validation_s = time.perf_counter() - checked
    return plan
