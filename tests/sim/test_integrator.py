"""The 2 ms RK4 physics step is converged: halving it changes trajectories by less than stated bounds."""

import numpy as np

from flightstack.mission import Pentagon
from quadstack.lockstep import LockstepVehicle
from sim import dynamics
from sim.vehicle_model import QuadrotorParams, hover_rotor_speed, steady_rotor_voltage
from sim.world import PHYSICS_STEP_NS, World


def _open_loop(substeps: int) -> np.ndarray:
    """5 s of airborne flight under wobbling voltages (the vehicle rolls, pitches and yaws)."""
    p = dynamics.as_params(QuadrotorParams())
    x = dynamics.initial_state(p, (0.0, 0.0, 50.0))
    x[13:17] = hover_rotor_speed(p)
    v0 = steady_rotor_voltage(p, hover_rotor_speed(p))
    out = []
    for k in range(500):
        t = k * 0.01
        volts = v0 + 0.3 * np.sin(2 * np.pi * np.array([0.5, 0.7, 0.9, 1.1]) * t)
        x = dynamics.step(x, volts, p, 0.01, substeps)
        out.append(x.copy())
    return np.array(out)


def test_rk4_is_fourth_order_in_the_air():
    """Halving h divides the error by about 16 (RK4), and at h = 2 ms the position error is < 1e-9 m."""
    h5ms, h2ms, h1ms, h05ms = (_open_loop(n) for n in (2, 5, 10, 20))
    e_coarse = np.abs(h2ms - h05ms)[:, 0:3].max()
    e_fine = np.abs(h1ms - h05ms)[:, 0:3].max()
    assert e_coarse < 1e-9
    assert 8.0 < e_coarse / e_fine < 32.0  # ~16 for a fourth-order method (the reference has its own error)
    assert np.abs(h5ms - h05ms)[:, 0:3].max() > e_coarse  # and the coarser step is worse: the test can fail


def test_halving_the_step_barely_moves_the_closed_loop_flight():
    """Take-off and 50 s of the pentagon, flown with 2 ms and 1 ms physics steps and the same noise:
    the true paths differ by < 1e-4 m. The difference (2.3e-5 m measured) comes from the lift-off instant,
    which the contact model resolves to one physics step; airborne RK4 error is far smaller."""

    def fly(step_ns):
        v = LockstepVehicle(world=World(3, physics_step_ns=step_ns))
        items = Pentagon().items((0.0, 0.0), 1.0)
        path = []
        for k in range(6000):
            if k == 100:
                v.stack.start_mission(items)
            v.step()
            path.append(v.world.state[0:3].copy())
        return np.array(path)

    coarse, fine = fly(PHYSICS_STEP_NS), fly(PHYSICS_STEP_NS // 2)
    assert coarse[-1, 2] > 2.5  # it is flying the pentagon, 3 m up
    assert np.abs(coarse - fine).max() < 1e-4
