"""Rotor-disc distances between vehicles and the near-collision monitor."""

import numpy as np
import pytest

from frames.rotations import quat_from_euler, rot_from_quat
from sim import dynamics
from sim.proximity import ROTOR_RADIUS, ProximityMonitor, RotorGeometry
from sim.vehicle_model import QuadrotorParams

P = QuadrotorParams()


def _state(position, roll=0.0, pitch=0.0, yaw=0.0) -> np.ndarray:
    x = dynamics.initial_state(P, tuple(position))
    x[dynamics.QUAT] = quat_from_euler(roll, pitch, yaw)
    return x


def _brute_force(a: np.ndarray, b: np.ndarray) -> float:
    """Least distance between dense samples of every rotor disc of the two vehicles (filled discs)."""
    radii = np.linspace(0.0, ROTOR_RADIUS, 12)
    angles = np.linspace(0.0, 2 * np.pi, 96, endpoint=False)
    disc = np.array([[r * np.cos(t), r * np.sin(t), 0.0] for r in radii for t in angles])
    offsets = RotorGeometry().offsets

    def points(state):
        rot = rot_from_quat(state[dynamics.QUAT])
        return np.concatenate([state[dynamics.POS] + (o + disc) @ rot.T for o in offsets])

    pa, pb = points(a), points(b)
    return float(min(np.min(np.linalg.norm(pa[k:k + 512, None] - pb[None], axis=-1)) for k in range(0, len(pa), 512)))


def test_side_by_side_the_discs_are_centre_distance_less_two_reaches():
    geometry = RotorGeometry()
    assert geometry.reach == pytest.approx(0.34)
    for d in (0.7, 0.8, 1.0):
        distance = geometry.disc_distance(_state((0, 0, 1)), _state((d, 0, 1)))
        assert distance == pytest.approx(d - 0.68, abs=3e-4)
    assert geometry.disc_distance(_state((0, 0, 1)), _state((0.45, 0, 1))) == 0.0  # the thesis's ds: they touch


def test_stacked_discs_are_their_height_apart():
    geometry = RotorGeometry()
    assert geometry.disc_distance(_state((0, 0, 1)), _state((0, 0, 1.3))) == pytest.approx(0.3, abs=1e-12)
    assert geometry.disc_distance(_state((0, 0, 1)), _state((0.1, 0.05, 1.3), yaw=0.4)) == pytest.approx(0.3, abs=1e-12)


def test_tilted_vehicles_against_brute_force():
    rng = np.random.default_rng(4)
    geometry = RotorGeometry()
    for _ in range(6):
        a = _state((0, 0, 1), *rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi))
        b = _state(rng.uniform((0.5, -0.3, 0.8), (0.9, 0.3, 1.2)), *rng.uniform(-0.5, 0.5, 2), rng.uniform(-np.pi, np.pi))
        exact = geometry.disc_distance(a, b)
        brute = _brute_force(a, b)
        # the rim sampling overestimates by at most 0.24 mm; the brute force (a subset of the discs) by up to 4 mm
        assert exact <= brute + 2.4e-4
        assert exact >= brute - 0.005


def test_the_monitor_reports_each_approach_once():
    monitor = ProximityMonitor(clearance=0.05)
    far = [_state((0, 0, 1)), _state((1.5, 0, 1)), _state((0, 1.0, 1))]
    assert monitor.check(far, 0) == []
    close = [_state((0, 0, 1)), _state((0.72, 0, 1)), _state((0, 1.0, 1))]  # discs 0.04 m apart
    events = monitor.check(close, 10)
    assert [(e.i, e.j) for e in events] == [(0, 1)]
    assert events[0].distance_m == pytest.approx(0.04, abs=3e-4) and events[0].time_ns == 10
    assert monitor.check(close, 20) == []  # still close: the same approach
    assert monitor.check(far, 30) == []
    assert [(e.i, e.j) for e in monitor.check(close, 40)] == [(0, 1)]  # a new approach


def test_at_the_demo_safety_distance_rotors_keep_the_clearance():
    from quadstack.fleet_flight import DEFAULT_CLEARANCE_M
    from quadstack.formation_instance import DEMO_DS

    monitor = ProximityMonitor(DEFAULT_CLEARANCE_M)
    worst = [_state((0, 0, 1)), _state((DEMO_DS - 2 * 0.02, 0, 1))]  # 2 cm of tracking error each
    assert monitor.check(worst, 0) == []


def test_a_negative_clearance_is_refused():
    with pytest.raises(ValueError):
        ProximityMonitor(-0.1)
