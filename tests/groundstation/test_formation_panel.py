"""The Formation tab without a browser, against two in-process SITL vehicles over loopback MAVLink (the app on
simulated time, as in test_app_panels): plan and preview the seeded family; plan from where the vehicles stand,
execute (take-off included) over the ground station's link and hold at the targets, checked on the vehicles'
true positions; then fly back from there and land; then abort a flight half-way."""

import numpy as np
import pytest

from formation.executor import Phase
from groundstation.formation_panel import PROXIMITY_MARGIN_M


def test_plan_and_preview(gs):
    panel = gs.app.formation
    plan = panel.make_plan()
    assert plan is not None and len(plan.instance.starts) == 2 and panel.system_ids == [1, 2]
    assert "thesis:" in panel.plan_md.content and "; safe" in panel.plan_md.content
    assert panel.layers.starts.visible and panel.layers.targets.visible and not panel.layers.fixed.visible
    assert plan.makespan <= panel.time.max <= plan.makespan + 0.01
    assert panel.figure is not None and len(panel.figure.series) == 5  # t, ds, least of all pairs, flown, to the other
    assert np.isnan(panel.figure.data[3]).all()  # nothing flown yet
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


def test_execute_takes_off_flies_holds_lands_and_aborts(gs):
    panel = gs.app.formation
    panel.starts.value = "where the vehicles are"  # on the floor: straight above them at the take-off height
    plan = panel.make_plan()
    assert plan is not None, panel.plan_md.content
    assert plan.instance.starts[:, 2] == pytest.approx([gs.app.takeoff_alt.value] * 2)
    panel.finish.value = "hold at the targets"
    panel.execute()
    assert panel.executor is not None and panel.executor.active
    gs.run_until(lambda: panel.executor.phase is Phase.PLAN, 90, "both took off and went to OFFBOARD")
    gs.run_until(lambda: not panel.executor.active, 4 * plan.makespan + 30, "the plan flown")
    gs.app.refresh_panels()
    assert panel.executor.phase is Phase.DONE, panel.flight_md.content
    assert "every vehicle in HOLD at its target" in panel.flight_md.content
    for sid, target in zip(panel.system_ids, plan.assignment):
        v = gs.link.vehicles[sid].state
        assert v.mode == "HOLD" and v.armed
        truth = gs.vehicle(sid).vehicle.world.state[0:3]  # m, K_E: the simulation's truth
        assert np.linalg.norm(truth - plan.instance.targets[target]) < 0.1
    assert panel.executor.result.min_estimated_distance_m >= plan.instance.ds - PROXIMITY_MARGIN_M
    flown = np.asarray(panel.figure.data[3])  # Fig. 4.18: the least distance flown, beside the plan's
    assert np.isfinite(flown).sum() > 0.9 * len(flown)
    assert np.nanmin(flown) == pytest.approx(np.min(panel.figure.data[2]), abs=0.1)
    # from where they hover, back to where they stood, and land
    spawn = {sid: gs.vehicle(sid).vehicle.world.state[0:2].copy() for sid in panel.system_ids}
    plan = panel.make_plan()
    panel.finish.value = "fly back and land"
    panel.execute()
    gs.run_until(lambda: not panel.executor.active, 4 * plan.makespan + 60, "there, back and landed")
    assert panel.executor.phase is Phase.DONE, panel.executor.result
    assert all(not v.state.armed for v in gs.link.vehicles.values())
    for sid in panel.system_ids:
        assert gs.vehicle(sid).vehicle.world.state[0:2] == pytest.approx(spawn[sid], abs=0.1)
    # a third run, aborted half-way: both vehicles in HOLD where they are
    panel.seed.value = 5
    plan = panel.make_plan()
    panel.finish.value = "hold at the targets"
    panel.execute()
    gs.run_until(lambda: panel.executor.phase is Phase.PLAN and panel.executor.plan_time() > plan.makespan / 3, 90,
                 "a third of the way")
    panel.abort()
    gs.run(2.0)
    gs.app.refresh_panels()
    assert panel.executor.phase is Phase.ABORTED and "aborted by the operator" in panel.executor.result.reason
    assert "HOLD all" in panel.flight_md.content
    assert all(v.state.mode == "HOLD" for v in gs.link.vehicles.values())
