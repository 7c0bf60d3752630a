"""GenCorrRoute (Table 4.2) on hand-built cases, virtual targets (4.35), the one-step schedule (4.25)-(4.34)."""

import numpy as np

from formation.correction import GOAL, START, TARGET, VIRTUAL, ChainBuilder, one_step_fraction, schedule_route
from formation.distance import PREMISE_C, increased_distance, point_segment_distance
from formation.instance import sphere_points

DS = 0.45


def _builder(start, goal, starts=(), targets=(), virtual=(), fixed=()):
    """Rows: the route's start, other starts, occupied targets, virtual points, the goal."""
    points = np.vstack([np.reshape(start, (1, 3)), np.reshape(starts, (-1, 3)), np.reshape(targets, (-1, 3)),
                        np.reshape(virtual, (-1, 3)), np.reshape(goal, (1, 3))])
    kinds = np.array([START] * (1 + len(starts)) + [TARGET] * len(targets) + [VIRTUAL] * len(virtual) + [GOAL])
    builder = ChainBuilder(points, kinds, np.reshape(np.asarray(fixed, dtype=float), (-1, 3)), DS)
    avoid = kinds != GOAL
    avoid[0] = False
    return builder, avoid, len(points) - 1


def test_free_segment_is_its_own_route():
    builder, avoid, goal = _builder([0, 0, 0], [2, 0, 0], targets=[[1, 0.6, 0]])
    assert builder.route(0, goal, avoid) == [0, goal]


def test_the_point_nearer_the_segment_is_taken_and_the_chain_is_in_route_order():
    # Fig. 4.7: T_x (row 2) is nearer the segment than T_a (row 1) and is found first; the chain still runs
    # S, T_a, T_x, T, every point closer to T than the one before.
    builder, avoid, goal = _builder([0, 0, 0], [3, 0, 0], targets=[[1.0, 0.3, 0.0], [2.0, 0.05, 0.0]])
    found = []
    original = builder._generate

    def spy(s, t, mask, depth):
        found.append((s, t))
        return original(s, t, mask, depth)

    builder._generate = spy
    assert builder.route(0, goal, avoid) == [0, 1, 2, goal]
    assert found[1] == (0, 2)                                   # the first split is at T_x, the nearest


def test_target_trapped_by_two_starts_gives_no_route():
    builder, avoid, goal = _builder([0, 0, 0], [2, 0, 0], starts=[[2.3, 0, 0.2], [1.8, 0.0, -0.3]])
    assert builder.route(0, goal, avoid) is None


def test_a_start_nearest_the_segment_gives_no_route():
    builder, avoid, goal = _builder([0, 0, 0], [2, 0, 0], starts=[[1.0, 0.1, 0]], targets=[[1.4, 0.3, 0]])
    assert builder.route(0, goal, avoid) is None
    # The same point as an occupied target is a chain point.
    builder, avoid, goal = _builder([0, 0, 0], [2, 0, 0], targets=[[1.0, 0.1, 0], [3.0, 3.0, 0]])
    assert builder.route(0, goal, avoid) == [0, 1, goal]


def test_a_fixed_point_is_passed_on_virtual_targets_only():
    start, fixed, goal_point = np.array([0, 0, 1.0]), np.array([0, 0, 2.0]), np.array([0, 0, 3.0])
    builder, avoid, goal = _builder(start, goal_point, fixed=[fixed])
    assert builder.route(0, goal, avoid) is None
    virtual = sphere_points(fixed, PREMISE_C * DS, DS)
    builder, avoid, goal = _builder(start, goal_point, virtual=virtual, fixed=[fixed])
    chain = builder.route(0, goal, avoid)
    assert chain is not None and len(chain) > 2
    path = builder.points[chain]
    assert all(point_segment_distance(fixed, a, b) >= DS for a, b in zip(path[:-1], path[1:]))


def test_sphere_points_count_and_spacing():
    for radius, count in ((2 * DS, 49), (PREMISE_C * DS, 32)):
        points = sphere_points(np.zeros(3), radius, DS)
        assert len(points) == count
        assert np.allclose(np.linalg.norm(points, axis=1), radius)
        gaps = np.linalg.norm(points[:, None] - points[None], axis=2) + np.eye(count) * 9
        assert 0.8 * DS < gaps.min(axis=1).min() and gaps.min(axis=1).max() < 1.3 * DS


def test_schedule_delays_the_start_vehicle_until_the_chain_vehicle_is_clear():
    # S -> T_i -> T with S close to the second leg: both leaving at once would collide.
    points = np.array([[0.0, 0.0, 0.0], [0.55, 0.0, 0.0], [0.2, 0.7, 0.0]])
    kinds = np.array([START, TARGET, GOAL])
    builder = ChainBuilder(points, kinds, np.empty((0, 3)), DS)
    occupant = np.array([0, 1, -1])
    route = schedule_route([0, 1, 2], builder, occupant, points[:2], np.array([0, 1]))
    assert route is not None and 0.0 < route.beta <= 0.5
    first, second = route.motions
    assert (first.vehicle, second.vehicle) == (0, 1)
    grid = np.linspace(0, 1, 20001)
    at = [np.column_stack([np.interp(grid, m.tau, m.points[:, k]) for k in range(3)]) for m in route.motions]
    assert np.min(np.linalg.norm(at[0] - at[1], axis=1)) >= DS - 1e-9
    # Without the delay they would come closer than ds.
    assert np.min(np.linalg.norm(points[0] + grid[:, None] * (points[1] - points[0]) - at[1], axis=1)) < DS


def _one_step_configurations(rng, count):
    """Planar S, T_i, T: T_i conflicts with segment S T and is closer to T than S, |S T_i| >= d'_s (T_i was
    not excluded), |T_i T| > c ds (target spacing)."""
    c, d_inc = PREMISE_C, increased_distance(PREMISE_C, DS)
    while count:
        r, big = rng.uniform(d_inc, 2 * c * DS), rng.uniform(c * DS, 3 * c * DS)
        away = rng.uniform(-np.pi, np.pi)
        s, ti = np.zeros(3), np.array([r, 0.0, 0.0])
        t = ti + big * np.array([np.cos(away), np.sin(away), 0.0])
        if point_segment_distance(ti, s, t) < DS and big < np.linalg.norm(t - s):
            count -= 1
            yield s, ti, t


def test_one_step_correction_needs_at_most_half_the_step_and_is_never_slower():
    rng = np.random.default_rng(7)
    grid = np.linspace(0.0, 1.0, 4001)[:, None]
    worst_beta, worst_ratio = 0.0, 0.0
    for s, ti, t in _one_step_configurations(rng, 400):
        beta = one_step_fraction(s, ti, t, DS)
        assert beta is not None and beta <= 0.5
        worst_beta = max(worst_beta, beta)
        second = ti + grid * (t - ti)
        first = np.where(grid < beta, s, s + np.clip((grid - beta) / (1 - beta), 0, 1) * (ti - s))
        assert np.min(np.linalg.norm(first - second, axis=1)) >= DS - 2e-3
        r, big = np.linalg.norm(ti - s), np.linalg.norm(t - ti)
        ratio = max(big, r / (1 - beta)) / (r + big)           # (4.30) / (4.31)
        assert ratio <= 1.0
        worst_ratio = max(worst_ratio, ratio)
    assert worst_beta > 0.0


def test_one_step_fraction_is_zero_when_the_second_leg_is_clear():
    s, ti, t = np.zeros(3), np.array([0.6, 0.0, 0.0]), np.array([0.6, 3.0, 0.0])
    assert one_step_fraction(s, ti, t, DS) == 0.0
