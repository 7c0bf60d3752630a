"""Planner properties on seeded instances (Theorems 4.4.1-4.4.2), refusals, the obstacle example, CAPT."""

import math

import numpy as np
import pytest

from formation.capt import plan_capt
from formation.distance import PREMISE_C, TRAPPED_C
from formation.instance import Instance, obstacle_instance, scattered_instance
from formation.plan import PlanRefused
from formation.planner import PlannerOptions, plan_formation
from formation.validate import validate


def _sampled_min_distance(paths, points, dt):
    """Independent of both the planner and the validator: positions every dt seconds."""
    end = max(p[-1, 0] for p in paths)
    clock = np.arange(0.0, end + dt, dt)
    at = np.stack([np.column_stack([np.interp(clock, p[:, 0], p[:, 1 + k]) for k in range(3)]) for p in paths])
    i, j = np.triu_indices(len(paths), 1)
    pairs = np.min(np.linalg.norm(at[i] - at[j], axis=2))
    fixed = min((np.min(np.linalg.norm(at - q, axis=2)) for q in points), default=math.inf)
    return min(pairs, fixed)


def _check_plan(instance, plan):
    n = len(instance.starts)
    report = plan.validation
    assert report.ok and report.all_reached, report.reason
    assert report.min_distance_m >= instance.ds - 1e-9
    assert report.max_speed_mps <= instance.v_max * (1 + 1e-9)
    working = instance.movers
    assert sorted(plan.assignment[working].tolist()) == list(range(len(instance.targets)))
    paths = plan.paths()
    assert len(paths) == n
    for v in working:
        assert np.allclose(paths[v][0, 1:], instance.starts[v]) and paths[v][0, 0] == 0.0
        assert np.allclose(paths[v][-1, 1:], instance.targets[plan.assignment[v]])
    early = [s for s in plan.steps if s.phase in ("direct", "correction")]
    assert len(early) <= len(working)                                # Theorem 4.4.1
    assert sum(s.phase == "trapped" for s in plan.steps) <= 1         # Theorem 4.4.2
    if plan.steps[-1].phase == "trapped":
        assert all(s.phase != "trapped" for s in plan.steps[:-1])
    for step in plan.steps:
        assert step.duration > 0 and all(m.tau[0] >= 0 and m.tau[-1] == 1.0 for m in step.motions)
        moved = [m.vehicle for m in step.motions]
        assert len(moved) == len(set(moved))
    return paths


@pytest.mark.parametrize("vehicles, seeds", [(25, range(20)), (50, range(10)), (100, range(3))])
def test_every_vehicle_reaches_a_distinct_target_never_closer_than_ds(vehicles, seeds):
    for seed in seeds:
        instance = scattered_instance(vehicles, seed)
        assert instance.premise_violation() is None
        plan = plan_formation(instance)
        paths = _check_plan(instance, plan)
        if vehicles == 25:
            dt = 2e-3
            assert _sampled_min_distance(paths, instance.fixed_points, dt) >= instance.ds - 2 * instance.v_max * dt
        assert plan.steps[0].phase == "direct" and plan.steps[0].clique_size >= 2


def test_time_free_segment_distance_also_plans_safely():
    instance = scattered_instance(25, 4)
    timed = plan_formation(instance)
    untimed = plan_formation(instance, PlannerOptions(synchronised=False))
    _check_plan(instance, untimed)
    # The unified measure is the weaker condition, so its dual graph has every edge of the other (L6545).
    assert timed.steps[0].candidates == untimed.steps[0].candidates
    assert np.all(timed.steps[0].graph >= untimed.steps[0].graph)


def test_premise_violation_is_refused_with_the_pair():
    instance = scattered_instance(25, 0)
    starts = instance.starts.copy()
    starts[7] = starts[3] + np.array([0.5, 0.0, 0.0])
    crowded = Instance(starts=starts, targets=instance.targets, ds=instance.ds)
    with pytest.raises(PlanRefused) as refusal:
        plan_formation(crowded)
    assert refusal.value.reason.startswith("premise violated") and refusal.value.pair == (3, 7)


def test_below_the_premise_the_plan_is_safe_or_refused_never_unsafe():
    outcomes = []
    for seed in range(12):
        instance = scattered_instance(25, seed, c=1.3)
        try:
            plan = plan_formation(instance, PlannerOptions(require_premise=False))
        except PlanRefused as refusal:
            outcomes.append(refusal.reason)
            continue
        _check_plan(instance, plan)
        outcomes.append("planned")
    assert "planned" in outcomes


def test_obstacle_example_needs_its_virtual_targets():
    for seed in range(3):
        instance = obstacle_instance(18, 2, seed)
        assert instance.premise_violation() is None
        plan = plan_formation(instance)
        _check_plan(instance, plan)
        assert any(s.phase == "correction" and any(len(m.points) > 2 for m in s.motions) for s in plan.steps)
        broken = instance.starts[list(instance.malfunctioning)]
        working_paths = [plan.paths()[v] for v in instance.movers]
        assert _sampled_min_distance(working_paths, broken, 2e-3) >= instance.ds - 2e-3
        with pytest.raises(PlanRefused):
            plan_formation(instance, PlannerOptions(virtual_radius=None))


def test_obstacle_points_are_kept_clear():
    base = obstacle_instance(18, 2, 0)
    obstacles = base.starts[list(base.malfunctioning)]
    instance = Instance(starts=np.delete(base.starts, list(base.malfunctioning), axis=0), targets=base.targets,
                        obstacles=obstacles, ds=base.ds)
    plan = plan_formation(instance)
    _check_plan(instance, plan)
    assert plan.validation.min_obstacle_distance_m >= instance.ds


def test_capt_is_safe_above_sqrt2_and_blind_to_malfunctioning_vehicles():
    for seed in range(5):
        instance = scattered_instance(25, seed, c=TRAPPED_C * 1.01)
        plan = plan_capt(instance)
        assert plan.validation.ok and len(plan.steps) == 1
        gaps = [np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(25) * 9 for p in (instance.starts,
                                                                                       instance.targets)]
        spacing = min(np.min(g) for g in gaps)
        assert plan.validation.min_distance_m >= spacing / math.sqrt(2) - 1e-9
    unsafe = plan_capt(obstacle_instance(18, 2, 0))
    assert not unsafe.validation.ok and unsafe.validation.all_reached


def test_validator_catches_collisions_speeding_and_wrong_ends():
    instance = Instance(starts=[[0, 0, 1.0], [2, 0, 1.0]], targets=[[2, 0.1, 1.0], [0, 0.1, 1.0]], ds=0.45)
    crossing = [np.array([[0, 0, 0, 1.0], [2, 2, 0.1, 1.0]]), np.array([[0, 2, 0, 1.0], [2, 0, 0.1, 1.0]])]
    report = validate(instance, crossing, np.array([0, 1]))
    assert not report.ok and report.min_distance_m < 0.2 and report.pair == (0, 1)
    fast = [np.array([[0, 0, 0, 1.0], [1, 2, 0.1, 1.0]]), np.array([[0, 2, 0, 1.0], [1, 0, 0.1, 1.0]])]
    assert "speed" in validate(instance, fast, np.array([0, 1])).reason
    wrong = validate(instance, [np.array([[0, 0, 0, 1.0]]), np.array([[0, 2, 0, 1.0]])], np.array([0, 1]))
    assert not wrong.ok and not wrong.all_reached


def test_plan_json_paths_are_one_clock_and_the_instance_round_trips():
    instance = obstacle_instance(18, 2, 1)
    again = Instance.from_json(instance.to_json())
    assert np.array_equal(again.starts, instance.starts) and again.malfunctioning == instance.malfunctioning
    plan = plan_formation(instance)
    data = plan.to_json()
    paths = [np.array(p) for p in data["paths"]]
    assert all(p[-1, 0] == pytest.approx(data["makespan_s"]) for p in paths)
    assert validate(again, paths, np.array(data["assignment"])).ok
    assert len(data["steps"]) == len(plan.steps)


def test_premise_constant_is_the_default():
    assert PlannerOptions().premise_c == PREMISE_C
