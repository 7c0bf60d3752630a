"""The plan -> setpoints module: positions and velocities at breakpoints and mid-segment, the smooth common clock,
the prefilter's inverse (against the flight stack's own prefilter), the plan there and back."""

import numpy as np
import pytest

from flightstack.guidance.prefilter import third_order_lag
from formation.instance import scattered_instance
from formation.planner import plan_formation
from formation.setpoints import MIN_INTERVAL_S, STRETCH, FlightProgram, PlanSetpoints, there_and_back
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


def test_the_common_clock_rests_at_every_breakpoint_and_never_outruns_the_plan():
    program = FlightProgram(PATHS, tf_pos=0.0)
    assert list(program.plan_times) == [0.0, 1.0, 3.0, 4.0]
    assert list(np.diff(program.flight_times)) == pytest.approx([MIN_INTERVAL_S, 2 * STRETCH, MIN_INTERVAL_S])
    for plan_t, flight_t in zip(program.plan_times, program.flight_times):
        sigma = program.clock(flight_t)
        assert sigma[0] == pytest.approx(plan_t) and sigma[1:3] == pytest.approx([0.0, 0.0], abs=1e-12)
        assert program.flight_time(plan_t) == pytest.approx(flight_t)
    times = np.linspace(-1.0, program.duration + 1.0, 5001)
    rates = np.array([program.clock(t)[1] for t in times])
    assert rates.max() == pytest.approx(1.0, abs=1e-3) and rates.min() >= 0.0
    sigma = np.array([program.plan_time(t) for t in times])
    assert np.all(np.diff(sigma) >= 0.0)
    # mid-way through the 2 m leg the clock is at the leg's middle, and with no prefilter u is the plan
    middle = 0.5 * (program.flight_times[1] + program.flight_times[2])
    assert program.plan_time(middle) == pytest.approx(2.0)
    position, velocity = program.setpoint(0, middle)
    assert position == pytest.approx((1.0, 0.0, 1.0)) and velocity == pytest.approx((1.0, 0, 0), abs=1e-9)


def test_the_prefilter_fed_the_setpoints_puts_out_the_plan():
    """The flight stack's prefilter (2.94), stepped at 100 Hz on the setpoints, is the plan to within 3 mm."""
    tf, dt = 0.2, 0.01
    program = FlightProgram(PATHS, tf_pos=tf)
    a, b = third_order_lag(tf, dt)
    state = np.zeros((3, 3))  # rows: value, rate, acceleration; columns: x, y, z
    state[0] = program.planned(0, -1.0)
    worst = 0.0
    for t in np.arange(-1.0, program.duration + 2.0, dt):
        u, _ = program.setpoint(0, t + dt / 2)  # the input held over the step, at its middle
        state = a @ state + np.outer(b, u)
        worst = max(worst, float(np.linalg.norm(state[0] - program.planned(0, t + dt))))
    assert worst < 0.003
    plain = FlightProgram(PATHS, tf_pos=0.0)  # the same motion without the inverse lags by about 3 T_f v
    lag = max(np.linalg.norm(plain.setpoint(0, t)[0] - program.setpoint(0, t)[0])
              for t in np.linspace(0, program.duration, 400))
    assert 0.3 < lag < 0.8


def test_setpoint_velocity_is_the_rate_of_the_setpoint():
    program = FlightProgram(PATHS, tf_pos=0.2)
    h = 1e-5
    for t in np.linspace(0.1, program.duration - 0.1, 37):
        p0, v = program.setpoint(0, t)
        p1, _ = program.setpoint(0, t + h)
        if not np.any(np.isclose(program.flight_times, t, atol=2 * h)):
            assert (p1 - p0) / h == pytest.approx(v, abs=1e-3)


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


def test_a_flown_program_keeps_the_plans_distances():
    """On the common clock every instant is one of the plan's: the least distance of the flown motion is the
    plan's (the validator's), and the setpoints stay within 2 m/s, the vehicle's limit."""
    plan = plan_formation(scattered_instance(10, 3))
    program = FlightProgram(plan.paths(), tf_pos=0.2)
    times = np.linspace(0.0, program.duration, 6001)
    positions = np.array([program.all_planned(t) for t in times])
    i, j = np.triu_indices(10, 1)
    least = np.linalg.norm(positions[:, i] - positions[:, j], axis=-1).min()
    assert plan.validation.min_distance_m - 1e-9 <= least <= plan.validation.min_distance_m + 0.01
    assert max(np.linalg.norm(program.all_setpoints(t)[1], axis=1).max() for t in times[::10]) < 2.0


def test_paths_out_of_order_are_refused():
    with pytest.raises(ValueError):
        PlanSetpoints([np.array([[1.0, 0, 0, 0], [0.5, 0, 0, 1]])])
