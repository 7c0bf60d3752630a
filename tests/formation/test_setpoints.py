"""The plan -> setpoints module: positions and velocities at breakpoints and mid-segment, the lead, the return."""

import numpy as np
import pytest

from formation.instance import scattered_instance
from formation.planner import plan_formation
from formation.setpoints import PlanSetpoints, prefilter_lead, there_and_back
from formation.validate import validate

# vehicle 0: waits 1 s, 2 m east in 2 s, 1 m up in 1 s; vehicle 1 holds still
PATHS = [np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0], [3.0, 2.0, 0.0, 1.0], [4.0, 2.0, 0.0, 2.0]]),
         np.array([[0.0, 1.0, 1.0, 1.0], [4.0, 1.0, 1.0, 1.0]])]


def test_breakpoints_and_mid_segment():
    s = PlanSetpoints(PATHS)
    cases = {  # t: (position, velocity) of vehicle 0
        -1.0: ((0, 0, 1), (0, 0, 0)),
        0.0: ((0, 0, 1), (0, 0, 0)),
        0.5: ((0, 0, 1), (0, 0, 0)),
        1.0: ((0, 0, 1), (1, 0, 0)),  # a breakpoint takes the velocity of the segment it starts
        2.0: ((1, 0, 1), (1, 0, 0)),
        3.0: ((2, 0, 1), (0, 0, 1)),
        3.25: ((2, 0, 1.25), (0, 0, 1)),
        4.0: ((2, 0, 2), (0, 0, 0)),
        9.0: ((2, 0, 2), (0, 0, 0)),
    }
    for t, (p, v) in cases.items():
        position, velocity = s.planned(0, t)
        assert position == pytest.approx(p, abs=1e-12), t
        assert velocity == pytest.approx(v, abs=1e-12), t
    assert s.planned(1, 2.0)[0] == pytest.approx((1, 1, 1))
    assert s.makespan == 4.0


def test_lead_advances_setpoints_by_three_time_constants():
    assert prefilter_lead(0.2) == pytest.approx(0.6)
    s = PlanSetpoints(PATHS, lead_s=0.6)
    for t in (-0.6, 0.7, 1.9, 3.1):
        for k in (0, 1):
            assert np.allclose(s.setpoint(k, t), s.planned(k, t + 0.6))
    positions, velocities = s.all_setpoints(1.4)
    assert positions[0] == pytest.approx((1.0, 0.0, 1.0)) and velocities[0] == pytest.approx((1.0, 0.0, 0.0))
    assert not s.done(3.3) and s.done(3.4)


def test_every_instant_matches_the_plan_on_a_real_plan():
    """On a planned change the setpoints interpolate every path exactly, and their velocity is its slope."""
    plan = plan_formation(scattered_instance(10, 3))
    s = PlanSetpoints(plan.paths())
    for k, path in enumerate(plan.paths()):
        for a, b in zip(path[:-1], path[1:]):
            if b[0] - a[0] < 1e-9:
                continue
            mid = 0.5 * (a[0] + b[0])
            p, v = s.planned(k, mid)
            assert p == pytest.approx(0.5 * (a[1:] + b[1:]), abs=1e-9)
            assert v == pytest.approx((b[1:] - a[1:]) / (b[0] - a[0]), abs=1e-9)
            assert np.linalg.norm(v) <= plan.instance.v_max + 1e-9


def test_there_and_back_is_as_safe_as_the_plan():
    plan = plan_formation(scattered_instance(10, 3))
    paths = there_and_back(plan.paths(), 2.0)
    s = PlanSetpoints(paths)
    assert s.makespan == pytest.approx(2 * plan.makespan + 2.0)
    for k in range(10):
        assert s.planned(k, plan.makespan + 1.0)[0] == pytest.approx(plan.paths()[k][-1, 1:])
        assert s.planned(k, s.makespan)[0] == pytest.approx(plan.paths()[k][0, 1:])
        t = 0.3 * plan.makespan
        assert s.planned(k, t)[0] == pytest.approx(s.planned(k, s.makespan - t)[0])
    report = validate(plan.instance, paths, plan.assignment)  # the independent validator, on the whole clock
    assert report.min_distance_m >= plan.instance.ds - 1e-9
    assert report.min_distance_m == pytest.approx(plan.validation.min_distance_m, abs=1e-6)


def test_paths_out_of_order_are_refused():
    with pytest.raises(ValueError):
        PlanSetpoints([np.array([[1.0, 0, 0, 0], [0.5, 0, 0, 1]])])
