"""LockstepFleet: closed loop, each vehicle flies bit for bit as the same vehicle does as a LockstepVehicle, in
any row of the fleet, with its own parameters and battery."""

import numpy as np

from flightstack.mission import Pentagon
from flightstack.params import ParamRegistry
from quadstack.lockstep import LockstepFleet, LockstepVehicle
from sim import dynamics
from sim.battery import BatterySpec
from sim.vehicle_model import QuadrotorParams
from sim.world import World

VEHICLES = 5
STEPS = 1200  # 12 s: on the ground, take-off at 1 s, the lead-in of the pentagon
TAKEOFF_STEP = 100


def _registry(k: int) -> ParamRegistry:
    registry = ParamRegistry()
    if k == 3:
        registry.set("BS_POS_A1", 1.4)  # a stiffer position loop
    return registry


def _world_args(k: int) -> dict:
    """Vehicle k's world: its own spawn point; vehicle 1 with a 0.5 Ah pack at 30 % charge."""
    p = dynamics.as_params(QuadrotorParams())
    args = {"initial_state": dynamics.initial_state(p, (0.6 * k - 1.2, 0.3, None))}
    if k == 1:
        args["battery"] = BatterySpec(capacity_ah=0.5, initial_charge=0.3)
    return args


def _seed(k: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([11, k])


def _trace(state, volts, estimate) -> np.ndarray:
    return np.concatenate([state, volts, np.ravel(estimate)])


def _fly_fleet(order: list[int]) -> dict[int, np.ndarray]:
    fleet = LockstepFleet(len(order))
    vehicles = [fleet.add(_seed(k), _registry(k), **_world_args(k)) for k in order]
    traces = {k: [] for k in order}
    for step in range(STEPS):
        if step == TAKEOFF_STEP:
            for row, k in enumerate(order):
                xy = tuple(vehicles[row].world.state[0:2])
                vehicles[row].stack.start_mission(Pentagon().items(xy, 1.0))
        fleet.step()
        for row, k in enumerate(order):
            v = vehicles[row]
            traces[k].append(_trace(v.world.state, v.volts, v.stack.estimator.out))
    return {k: np.array(t) for k, t in traces.items()}


def _fly_alone(k: int) -> np.ndarray:
    vehicle = LockstepVehicle(registry=_registry(k), world=World(_seed(k), **_world_args(k)))
    trace = []
    for step in range(STEPS):
        if step == TAKEOFF_STEP:
            xy = tuple(vehicle.world.state[0:2])
            vehicle.stack.start_mission(Pentagon().items(xy, 1.0))
        vehicle.step()
        trace.append(_trace(vehicle.world.state, vehicle.volts, vehicle.stack.estimator.out))
    return np.array(trace)


def test_every_vehicle_of_a_fleet_flies_as_it_does_alone_in_any_row():
    """Five vehicles, one with its own gains and one with a small pack, in order and in reverse order: each
    vehicle's true state, motor voltages and estimate at every step equal those of its LockstepVehicle."""
    in_order = _fly_fleet(list(range(VEHICLES)))
    reverse = _fly_fleet(list(reversed(range(VEHICLES))))
    for k in range(VEHICLES):
        alone = _fly_alone(k)
        assert np.array_equal(in_order[k], alone, equal_nan=True), k
        assert np.array_equal(reverse[k], alone, equal_nan=True), k
    heights = {k: in_order[k][-1, 2] for k in range(VEHICLES)}
    assert all(h > 0.9 for h in heights.values()), heights  # m: all took off
