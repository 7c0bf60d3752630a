"""The Formation tab without a browser, against two in-process SITL vehicles over loopback MAVLink (the app on
simulated time, as in test_app_panels): plan and preview the seeded family, then take off, plan from where the
vehicles are, execute over the ground station's link, and check the vehicles' true positions."""

import numpy as np
import pytest

from groundstation.formation_executor import PROXIMITY_MARGIN_M


def test_plan_and_preview(gs):
    panel = gs.app.formation
    plan = panel.make_plan()
    assert plan is not None and len(plan.instance.starts) == 2 and panel.system_ids == [1, 2]
    assert "thesis:" in panel.plan_md.content and "; safe" in panel.plan_md.content
    assert panel.layers.starts.visible and panel.layers.targets.visible and not panel.layers.fixed.visible
    assert plan.makespan <= panel.time.max <= plan.makespan + 0.01
    assert panel.figure is not None and len(panel.figure.series) == 4  # t, ds, least of all pairs, to the other
    panel.play.value = True
    gs.run_until(lambda: not panel.play.value, plan.makespan + 5.0, "the preview played to the end")
    assert panel.time.value == pytest.approx(plan.makespan, abs=0.01)
    assert panel.layers.vehicles.visible
    assert np.asarray(panel.layers.vehicles.points) == pytest.approx(plan.instance.targets[plan.assignment], abs=1e-3)
    assert panel.layers.pair_label.visible and panel.layers.pair_label.text.endswith("(#1-#2)")
    panel.play.value = True  # played to the end, Play starts it again
    gs.run(0.3)
    assert panel.play.value and 0.0 < panel.time.value < plan.makespan
    panel.planner.value = "capt"
    assert panel.make_plan().planner == "capt" and "capt:" in panel.plan_md.content


def test_execute_flies_the_plan_and_abort_holds(gs):
    panel = gs.app.formation
    panel.make_plan()
    panel.execute()
    assert panel.executor is None and "cannot start" in panel.flight_md.content  # on the ground
    panel.take_off_all()
    gs.run_until(lambda: all(v.state.landed == "in air" and v.state.mode == "HOLD" and v.state.position[2] > 1.4
                             for v in gs.link.vehicles.values()), 30, "both took off")
    gs.run(2.0)
    panel.starts.value = "where the vehicles are"
    plan = panel.make_plan()
    assert plan is not None, panel.plan_md.content
    panel.execute()
    assert panel.executor is not None and panel.executor.active
    gs.run_until(lambda: panel.executor.phase == "running", 10, "OFFBOARD for both")
    gs.run_until(lambda: not panel.executor.active, plan.makespan + 10, "the plan flown")
    gs.app.refresh_panels()
    assert panel.executor.phase == "done", panel.flight_md.content
    gs.run(3.0)
    for sid, target in zip(panel.system_ids, plan.assignment):
        v = gs.link.vehicles[sid].state
        assert v.mode == "HOLD"
        truth = gs.vehicle(sid).vehicle.world.state[0:3]  # m, K_E: the simulation's truth
        assert np.linalg.norm(truth - plan.instance.targets[target]) < 0.1
    assert panel.executor.min_distance[0] >= plan.instance.ds - PROXIMITY_MARGIN_M
    # a second run, aborted half-way: both vehicles in HOLD where they are
    panel.starts.value = "where the vehicles are"
    panel.seed.value = 5
    plan = panel.make_plan()
    panel.execute()
    gs.run_until(lambda: panel.executor.phase == "running" and panel.executor.plan_time > plan.makespan / 3, 15,
                 "a third of the way")
    panel.abort()
    gs.run(2.0)
    assert panel.executor.phase == "held" and "aborted by the operator" in panel.executor.reason
    assert all(v.state.mode == "HOLD" for v in gs.link.vehicles.values())
