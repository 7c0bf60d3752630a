"""Ground contact: the vehicle rests on the floor and cannot fall through it."""

import numpy as np

from frames.rotations import rot_from_quat
from sim import dynamics
from sim.vehicle_model import QuadrotorParams, hover_rotor_speed, steady_rotor_voltage
from sim.world import World


def test_unpowered_vehicle_stays_put_on_the_floor():
    """Disarmed on the floor for 10 s: position, attitude and velocity do not change at all."""
    w = World(1)
    x0 = w.state.copy()
    for _ in range(1000):
        w.advance(np.zeros(4), 10_000_000)
    np.testing.assert_array_equal(w.state, x0)


def test_dropped_vehicle_lands_and_never_goes_below_the_floor():
    """Motors off from 0.5 m up and tilted: it falls, touches down once, and comes to rest level on its
    gear at rest_height with its yaw kept."""
    p = dynamics.as_params(QuadrotorParams())
    x = dynamics.initial_state(p, (1.0, -1.0, 0.5), yaw=0.7)
    from frames.rotations import quat_from_euler

    x[6:10] = quat_from_euler(0.2, -0.1, 0.7)
    w = World(1, initial_state=x)
    lowest = np.inf
    for _ in range(200):
        w.advance(np.zeros(4), 10_000_000)
        lowest = min(lowest, w.state[2])
    assert lowest >= p.rest_height
    assert w.state[2] == p.rest_height
    np.testing.assert_array_equal(w.state[3:6], 0.0)
    np.testing.assert_allclose(rot_from_quat(w.state[6:10])[2, 2], 1.0, atol=1e-12)
    from frames.rotations import euler_from_quat

    assert abs(euler_from_quat(w.state[6:10])[2] - 0.7) < 1e-9


def test_vehicle_lifts_off_only_when_lift_exceeds_weight():
    """Rotors just below hover speed keep it on the floor; just above, it climbs."""
    p = QuadrotorParams()
    hover = hover_rotor_speed(p)
    for factor, climbs in ((0.99, False), (1.01, True)):
        x = dynamics.initial_state(dynamics.as_params(p))
        x[13:17] = factor * hover
        w = World(1, initial_state=x)
        for _ in range(50):
            w.advance(np.full(4, steady_rotor_voltage(p, factor * hover)), 10_000_000)
        assert bool(w.state[2] > p.rest_height + 1e-3) is climbs
