"""The constants and distance measures of 4.4 against brute force."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from formation.distance import (
    EQUILATERAL_C,
    PREMISE_C,
    TRAPPED_C,
    increased_distance,
    motion_distance,
    point_path_distance,
    point_segment_distance,
    segment_segment_distance,
    synchronised_distance,
    trapped_min_distance,
)

SAMPLES = np.linspace(0.0, 1.0, 4001)


def test_constants_and_the_increased_distance_ratio():
    assert PREMISE_C == pytest.approx(1.5119, abs=1e-4)
    assert EQUILATERAL_C == pytest.approx(1.1547, abs=1e-4)
    assert TRAPPED_C == pytest.approx(1.4142, abs=1e-4)
    ds = 0.45
    # (4.13) at c = 4/sqrt(7) keeps d / d'_s = sqrt(2), where d = c ds: the text's reason for the value.
    assert PREMISE_C * ds / increased_distance(PREMISE_C, ds) == pytest.approx(math.sqrt(2.0), rel=1e-12)
    assert increased_distance(PREMISE_C, ds) == pytest.approx(0.4811, abs=1e-4)
    assert PREMISE_C / TRAPPED_C - 1.0 < 0.07                   # "less than 7%"


@pytest.mark.parametrize("c", [math.sqrt(2.0), PREMISE_C, 1.8])
def test_trapped_minimum_distance_solves_the_problem_4_16(c):
    ds = 1.0
    q0 = np.array([c * ds, 0.0, 0.0])

    def gap(x):
        p1, q1, g = x[:3], x[3:6], x[6]
        d = g * (0.0 - q0) + (1.0 - g) * (p1 - q1)
        return d @ d

    constraints = [
        {"type": "ineq", "fun": lambda x: ds**2 - x[:3] @ x[:3]},
        {"type": "ineq", "fun": lambda x: ds**2 - (x[:3] - q0) @ (x[:3] - q0)},
        {"type": "ineq", "fun": lambda x: ds**2 - (x[3:6] - q0) @ (x[3:6] - q0)},
        {"type": "ineq", "fun": lambda x: (x[:3] - x[3:6]) @ (x[:3] - x[3:6]) - (c * ds) ** 2},
    ]
    rng = np.random.default_rng(4)
    best = np.inf
    for _ in range(30):
        x0 = np.concatenate([rng.uniform(-1, 2, 6), rng.uniform(0, 1, 1)])
        res = minimize(gap, x0, method="SLSQP", bounds=[(None, None)] * 6 + [(0.0, 1.0)], constraints=constraints,
                       options={"ftol": 1e-12, "maxiter": 500})
        if res.success and all(con["fun"](res.x) > -1e-7 for con in constraints):
            best = min(best, math.sqrt(max(res.fun, 0.0)))
    assert best == pytest.approx(trapped_min_distance(c, ds), abs=1e-4)


def _random_segments(rng, count):
    return [rng.uniform(-1.0, 1.0, (4, 3)) * rng.choice([0.01, 1.0], (4, 1)) for _ in range(count)]


def test_point_segment_distance_against_sampling():
    rng = np.random.default_rng(1)
    for p, a, b, _ in _random_segments(rng, 2000):
        sampled = np.min(np.linalg.norm(a + SAMPLES[:, None] * (b - a) - p, axis=1))
        exact = point_segment_distance(p, a, b)
        assert exact <= sampled + 1e-12
        assert sampled - exact <= np.linalg.norm(b - a) / 4000 + 1e-9


def test_segment_segment_distance_against_sampling():
    rng = np.random.default_rng(2)
    grid = np.linspace(0.0, 1.0, 201)
    for p0, p1, q0, q1 in _random_segments(rng, 300):
        on_p = p0 + grid[:, None] * (p1 - p0)
        on_q = q0 + grid[:, None] * (q1 - q0)
        sampled = np.min(np.linalg.norm(on_p[:, None] - on_q[None], axis=2))
        exact = segment_segment_distance(p0, p1, q0, q1)
        assert exact <= sampled + 1e-12
        assert sampled - exact <= (np.linalg.norm(p1 - p0) + np.linalg.norm(q1 - q0)) / 200 + 1e-9


def test_synchronised_distance_against_sampling_and_bounds():
    rng = np.random.default_rng(3)
    for p0, p1, q0, q1 in _random_segments(rng, 2000):
        rel = (p0 - q0) + SAMPLES[:, None] * ((p1 - q1) - (p0 - q0))
        sampled = np.min(np.linalg.norm(rel, axis=1))
        exact = synchronised_distance(p0, p1, q0, q1)
        assert exact <= sampled + 1e-12
        assert sampled - exact <= np.linalg.norm((p1 - q1) - (p0 - q0)) / 4000 + 1e-9
        # Never below the time-free distance of the segments; a vehicle standing still is a point.
        assert exact >= segment_segment_distance(p0, p1, q0, q1) - 1e-12
        assert synchronised_distance(p0, p1, q0, q0) == pytest.approx(point_segment_distance(q0, p0, p1), abs=1e-12)


def test_motion_distance_against_sampling():
    rng = np.random.default_rng(5)
    for _ in range(300):
        ka, kb = rng.integers(2, 5, 2)
        tau_a = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, ka - 2)]))
        tau_b = np.sort(np.concatenate([[rng.uniform(0, 0.5)], rng.uniform(0.5, 1, kb - 1)]))
        pa, pb = rng.uniform(-1, 1, (ka, 3)), rng.uniform(-1, 1, (kb, 3))
        at_a = np.column_stack([np.interp(SAMPLES, tau_a, pa[:, i]) for i in range(3)])
        at_b = np.column_stack([np.interp(SAMPLES, tau_b, pb[:, i]) for i in range(3)])
        sampled = np.min(np.linalg.norm(at_a - at_b, axis=1))
        exact = motion_distance(tau_a, pa, tau_b, pb)
        speed = max(np.max(np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t))
                    for t, p in ((tau_a, pa), (tau_b, pb)) if len(t) > 1)
        assert exact <= sampled + 1e-12
        assert sampled - exact <= 2 * speed / 4000 + 1e-9
        assert point_path_distance(pa[0], pb) <= np.min(np.linalg.norm(pb - pa[0], axis=1)) + 1e-12
