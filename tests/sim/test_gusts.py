"""The indoor airflow (sim/gusts.py): its statistics, a function of seed and time alone, how it enters the dynamics,
and that both controllers meet the same gusts."""

import math

import numpy as np
import pytest

from flightstack.mission import ItemKind, MissionItem
from flightstack.params import ParamRegistry
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepVehicle
from sim import dynamics
from sim.gusts import GUST, HOLD_NS, Gusts, GustSpec
from sim.vehicle_model import QuadrotorParams
from sim.world import World

SPEC = GustSpec()
HOURS_NS = 3600 * 10**9


@pytest.fixture(scope="module")
def an_hour():
    """An hour of gusts of seed 7, one row per hold period: (360000, 6)."""
    g = Gusts(7)
    return np.array([g.at(k * HOLD_NS) for k in range(HOURS_NS // HOLD_NS)])


def test_standard_deviation_and_mean_are_the_bounds_thirds(an_hour):
    """sigma = k / 3 per axis (0.4, 0.4, 0.25 N; 0.25, 0.25, 0.01 N m) to 5 % over an hour (about 3600
    correlation times: the estimate's own spread is about 1.2 %), mean within 4 standard errors of zero."""
    bounds = GUST.pack(force=SPEC.force_bound_n, torque=SPEC.torque_bound_nm)
    np.testing.assert_allclose(an_hour.std(axis=0), bounds / 3.0, rtol=0.05)
    standard_error = bounds / 3.0 * math.sqrt(2.0 * SPEC.correlation_time_s / 3600.0)
    assert np.all(np.abs(an_hour.mean(axis=0)) < 4.0 * standard_error)


def test_correlation_time_is_the_weights_pole(an_hour):
    """The autocorrelation at lag T = 0.5 s is exp(-1) (within 0.04, per axis); at 5 T it has died out (< 0.1)."""
    lag = round(SPEC.correlation_time_s * 1e9 / HOLD_NS)
    centred = an_hour - an_hour.mean(axis=0)

    def autocorrelation(k):
        return np.sum(centred[:-k] * centred[k:], axis=0) / np.sum(centred * centred, axis=0)

    np.testing.assert_allclose(autocorrelation(lag), math.exp(-1.0), atol=0.04)
    assert np.all(np.abs(autocorrelation(5 * lag)) < 0.1)


def test_bounded_by_the_designs_magnitudes(an_hour):
    """|d| <= k on every axis, and the clip is met (3 sigma is exceeded about 0.27 % of the time)."""
    bounds = GUST.pack(force=SPEC.force_bound_n, torque=SPEC.torque_bound_nm)
    peak = np.abs(an_hour).max(axis=0)
    assert np.all(peak <= bounds)
    np.testing.assert_array_equal(peak, bounds)
    clipped = np.mean(np.abs(an_hour) == bounds)
    assert 0.0005 < clipped < 0.01


def test_a_function_of_seed_and_time_alone():
    """Asked in any order (backwards, at random) the same values as asked forwards; held over a hold period; two
    objects of one seed agree, another seed differs, and a sequence seed works (the SITL's [seed, vehicle])."""
    times = np.arange(0, 120 * 10**9, HOLD_NS)
    forward = Gusts(3)
    ahead = np.array([forward.at(int(t)).copy() for t in times])
    shuffled = Gusts(3)
    order = np.random.default_rng(0).permutation(len(times))
    at_random = np.empty_like(ahead)
    for k in order:
        at_random[k] = shuffled.at(int(times[k]))
    np.testing.assert_array_equal(at_random, ahead)
    backwards = Gusts(3)
    np.testing.assert_array_equal(np.array([backwards.at(int(t)).copy() for t in times[::-1]])[::-1], ahead)
    np.testing.assert_array_equal(Gusts(3).at(5 * HOLD_NS + HOLD_NS - 1), ahead[5])
    assert not np.array_equal(np.array([Gusts(4).at(int(t)).copy() for t in times[:100]]), ahead[:100])
    assert not np.array_equal(Gusts([3, 1]).at(0), Gusts([3, 2]).at(0))


def test_the_disturbance_enters_the_dynamics_as_a_force_in_the_world_and_a_torque_in_the_body():
    """d_F adds d_F / m to the acceleration in K_E whatever the attitude; d_tau adds I^-1 d_tau to omega_dot in
    K_h; zero disturbance leaves the derivative bit-identical to the default parameters'."""
    x = dynamics.initial_state(dynamics.as_params(QuadrotorParams()), (0.0, 0.0, 2.0), yaw=0.7)
    x[dynamics.QUAT] = (0.9, 0.1, -0.2, 0.3) / np.linalg.norm((0.9, 0.1, -0.2, 0.3))
    x[dynamics.OMEGA] = (0.3, -0.2, 0.5)
    x[dynamics.ROTORS] = 330.0
    volts = np.full(4, 12.0)
    still = dynamics.derivative(x, volts, dynamics.as_params(QuadrotorParams()), False)
    gust = dict(gust_force_x=0.3, gust_force_y=-0.2, gust_force_z=0.1, gust_torque_x=0.2, gust_torque_y=-0.1,
                gust_torque_z=0.01)
    p = dynamics.as_params(QuadrotorParams(**gust))
    blown = dynamics.derivative(x, volts, p, False)
    np.testing.assert_allclose(blown[dynamics.VEL] - still[dynamics.VEL], np.array([0.3, -0.2, 0.1]) / p.mass,
                               rtol=1e-12)
    np.testing.assert_allclose(blown[dynamics.OMEGA] - still[dynamics.OMEGA],
                               np.array([0.2, -0.1, 0.01]) / np.array([p.ixx, p.iyy, p.izz]), rtol=1e-9)
    np.testing.assert_array_equal(np.delete(blown, np.r_[dynamics.VEL, dynamics.OMEGA]),
                                  np.delete(still, np.r_[dynamics.VEL, dynamics.OMEGA]))
    zero = dict.fromkeys(gust, 0.0)
    np.testing.assert_array_equal(dynamics.derivative(x, volts, dynamics.as_params(QuadrotorParams(**zero)), False),
                                  still)
    np.testing.assert_array_equal(dynamics.pack(p)[dynamics.GUST_PARAMS], list(gust.values()))


def _fly(ctrl_type: int, world: World, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Hover at 1.5 m and fly: the disturbance the world applied in each advance and the true position."""
    registry = ParamRegistry()
    registry.set("CTRL_TYPE", ctrl_type)
    vehicle = LockstepVehicle(registry=registry, world=world)
    applied, position = [], []
    for k in range(steps):
        if k == 300:
            vehicle.stack.start_mission([MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.5), 0.0),
                                         MissionItem.waypoint(0.5, 0.0, 1.5, 1.0)])
        vehicle.step()
        applied.append(vehicle.world.disturbance.copy())
        position.append(vehicle.world.state[dynamics.POS].copy())
    return np.array(applied), np.array(position)


def test_both_controllers_meet_the_same_gusts():
    """Backstepping and mu, same seed: the world applies the same disturbance in every control period, the
    gusts' value at the period's start, while the two vehicles fly different paths (the gusts do not depend on
    the vehicle); still air applies none."""
    steps = 1500
    gusts_bs, path_bs = _fly(0, World(5, gusts=Gusts(11)), steps)
    gusts_mu, path_mu = _fly(1, World(5, gusts=Gusts(11)), steps)
    expected = Gusts(11)
    np.testing.assert_array_equal(gusts_bs, gusts_mu)
    np.testing.assert_array_equal(gusts_bs, [expected.at((k + 1) * CONTROL_PERIOD_NS) for k in range(steps)])
    assert np.abs(path_bs - path_mu).max() > 0.01  # m: different controllers, different paths
    still, path_still = _fly(0, World(5), steps)
    assert not still.any()
    assert np.abs(path_bs - path_still).max() > 0.005  # m: the gusts move the vehicle
