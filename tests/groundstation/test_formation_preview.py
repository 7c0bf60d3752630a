"""The Formation panel's planning and preview logic without a GUI: instances from the fields, the plan sampled
at a time and over time (Fig. 4.18), checked against the plan's own paths and the validator."""

import json

import numpy as np
import pytest

from formation.instance import obstacle_instance, scattered_instance
from formation.plan import PlanRefused
from groundstation.formation_panel import plan_markdown
from groundstation.formation_preview import (
    PlanRequest,
    closest,
    distance_figure,
    make_plan,
    positions_at,
    request_instance,
    step_at,
    virtual_targets,
)


def test_the_seeded_family_for_the_connected_vehicles():
    inst = request_instance(PlanRequest(vehicles=6, seed=3, ds=0.5))
    ref = scattered_instance(6, 3, ds=0.5)
    assert np.array_equal(inst.starts, ref.starts) and np.array_equal(inst.targets, ref.targets) and inst.ds == 0.5
    with pytest.raises(ValueError, match="no vehicles"):
        request_instance(PlanRequest(vehicles=0))
    with pytest.raises(ValueError, match="planner"):
        request_instance(PlanRequest(vehicles=3, planner="astar"))


def test_starts_from_where_the_vehicles_are(tmp_path):
    file = tmp_path / "instance.json"
    file.write_text(json.dumps(scattered_instance(3, 1).to_json()))
    here = np.array([[-1.0, -1.0, 1.5], [0.0, -1.0, 1.5], [1.0, -1.0, 1.5]])
    inst = request_instance(PlanRequest(vehicles=3, instance_file=str(file), vehicle_starts=True), here)
    assert np.array_equal(inst.starts, here) and np.array_equal(inst.targets, scattered_instance(3, 1).targets)
    with pytest.raises(ValueError, match="2 vehicles for an instance of 3"):
        request_instance(PlanRequest(vehicles=3, instance_file=str(file), vehicle_starts=True), here[:2])
    with pytest.raises(ValueError, match="no position"):
        request_instance(PlanRequest(vehicles=3, vehicle_starts=True), np.vstack([here[:2], [np.nan] * 3]))
    with pytest.raises(OSError):
        request_instance(PlanRequest(vehicles=3, instance_file=str(tmp_path / "missing.json")))


def test_the_preview_follows_the_plan():
    plan = make_plan(scattered_instance(10, 2), "thesis")
    paths = plan.paths()
    assert positions_at(paths, 0.0) == pytest.approx(plan.instance.starts)
    assert positions_at(paths, plan.makespan + 1.0) == pytest.approx(plan.instance.targets[plan.assignment])
    for k, step in enumerate(plan.steps):
        assert step_at(plan, step.t_start) == k and step_at(plan, step.t_start + step.duration / 2) == k
        mid = step.t_start + step.duration / 2
        moving = {m.vehicle for m in step.motions}
        before, after = positions_at(paths, step.t_start), positions_at(paths, step.t_start + step.duration)
        assert set(np.flatnonzero(np.linalg.norm(after - before, axis=1) > 1e-9)) == moving
        assert positions_at(paths, mid)[list(moving)] != pytest.approx(before[list(moving)])
    assert step_at(plan, -1.0) == 0


def test_figure_4_18_data_against_the_validator():
    plan = make_plan(scattered_instance(12, 4), "thesis")
    paths = plan.paths()
    t, to_others, least = distance_figure(paths, 5, samples=2000)
    assert to_others.shape == (11, 2000) and t[0] == 0.0 and t[-1] == pytest.approx(plan.makespan)
    exact = plan.validation.min_distance_m
    dt = t[1] - t[0]
    assert exact - 1e-9 <= least.min() <= exact + 2 * plan.instance.v_max * dt  # sampled, never below the exact
    assert np.all(to_others >= least[None, :] - 1e-12)
    k = 777
    here = positions_at(paths, t[k])
    assert to_others[4, k] == pytest.approx(np.linalg.norm(here[4] - here[5]))
    assert to_others[5, k] == pytest.approx(np.linalg.norm(here[6] - here[5]))  # "others" skips vehicle 5
    assert least[k] == pytest.approx(closest(here)[0])


def test_obstacles_show_their_virtual_targets_and_capt_is_reported_unsafe():
    inst = obstacle_instance(18, 2, 0)
    assert len(virtual_targets(inst)) == 2 * 49  # 4.6.2: 49 per malfunctioning vehicle at 2 ds
    capt = make_plan(inst, "capt")
    assert not capt.validation.ok and "NOT SAFE" in plan_markdown(capt)
    text = plan_markdown(make_plan(inst, "thesis"))
    assert "| correction |" in text and "; safe" in text


def test_a_violated_premise_is_refused():
    inst = scattered_instance(4, 0)
    squeezed = request_instance(PlanRequest(vehicles=4, vehicle_starts=True),
                                np.array([[0.0, 0.0, 1.5], [0.5, 0.0, 1.5], [2.0, 0.0, 1.5], [-2.0, 0.0, 1.5]]))
    assert np.array_equal(squeezed.targets, inst.targets)
    with pytest.raises(PlanRefused, match="premise violated: starts 0 and 1"):
        make_plan(squeezed, "thesis")


def test_flown_distance_on_the_figure_clock():
    from groundstation.formation_preview import flown_on

    t = np.linspace(0.0, 4.0, 9)
    flown = [(1.0, 2.0), (2.0, 1.0), (3.0, 3.0), (5.0, 0.1)]  # the last row is on the way back: left out
    out = flown_on(t, flown)
    assert np.isnan(out[:2]).all() and np.isnan(out[-2:]).all()
    assert out[2:7] == pytest.approx([2.0, 1.5, 1.0, 2.0, 3.0])
    assert np.isnan(flown_on(t, [])).all()
