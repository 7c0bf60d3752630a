"""LockstepFleet: closed loop, each vehicle flies bit for bit as the same vehicle does as a LockstepVehicle, in
any row of the fleet, with its own parameters and battery."""

import numpy as np

from flightstack.commander import Commander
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


# ----- a group with its commanders: what each vehicle is told, and a failsafe -----

GROUP_STEPS = 2600  # 26 s: the battery failsafe comes about 9 s after its take-off at 3 s, the landing after it


def _commands(k: int, step: int, commander: Commander) -> None:
    """Vehicle 0 takes off at 3 s and flies a leg; 1 is armed at 12 s and takes off; 2 is armed at 3 s, disarmed
    at 6 s; 3 (a nearly empty pack) takes off at 3 s and its battery failsafe lands it."""
    if k == 0 and step == 300:
        assert commander.takeoff(1.0).accepted
    elif k == 0 and step == 900:
        assert commander.reposition(commander.home + np.array([0.5, 0.3, 1.2]), None).accepted
    elif k == 1 and step == 1200:
        assert commander.takeoff(0.8).accepted
    elif k == 2 and step == 300:
        assert commander.arm().accepted
    elif k == 2 and step == 600:
        assert commander.disarm().accepted
    elif k == 3 and step == 300:
        assert commander.takeoff(1.0).accepted


def _group_world_args(k: int) -> dict:
    p = dynamics.as_params(QuadrotorParams())
    args = {"initial_state": dynamics.initial_state(p, (1.0 * k - 1.5, -0.5, None))}
    if k == 3:
        args["battery"] = BatterySpec(capacity_ah=0.15, initial_charge=0.2)
    return args


def _group_trace(v, commander: Commander) -> np.ndarray:
    return np.concatenate([v.world.state, v.volts, np.ravel(v.stack.estimator.out), [commander.armed]])


def _fly_group(order: list[int]) -> tuple[dict[int, np.ndarray], dict[int, list[str]]]:
    fleet = LockstepFleet(len(order))
    vehicles = [fleet.add(_seed(k), None, **_group_world_args(k)) for k in order]
    commanders = [Commander(v.stack) for v in vehicles]
    traces, texts = {k: [] for k in order}, {k: [] for k in order}
    for step in range(GROUP_STEPS):
        for k, c in zip(order, commanders):
            _commands(k, step, c)
        fleet.step()
        for k, v, c in zip(order, vehicles, commanders):
            c.pose_received(v.last_pose_ns)
            c.update(v.time_ns)
            texts[k] += [n.text for n in c.notices]
            c.notices.clear()
            traces[k].append(_group_trace(v, c))
    return {k: np.array(t) for k, t in traces.items()}, texts


def _fly_group_alone(k: int) -> tuple[np.ndarray, list[str]]:
    traces, texts = _fly_group([k])
    return traces[k], texts[k]


def test_a_group_told_different_things_flies_each_as_alone():
    """Four vehicles with their commanders: one flies a take-off and a leg, one is armed later, one armed and
    disarmed, one lands on its battery failsafe; in a fleet, in both orders, each vehicle's state, voltages,
    estimate, arming and notices at every step equal those of the vehicle flown alone."""
    forward, forward_texts = _fly_group([0, 1, 2, 3])
    backward, backward_texts = _fly_group([3, 2, 1, 0])
    for k in range(4):
        alone, alone_texts = _fly_group_alone(k)
        assert np.array_equal(forward[k], alone, equal_nan=True), k
        assert np.array_equal(backward[k], alone, equal_nan=True), k
        assert forward_texts[k] == alone_texts == backward_texts[k], k
    assert any("battery critical" in t for t in forward_texts[3]), forward_texts[3]
    assert forward[3][-1, -1] == 0.0 and forward[3][:, 2].max() > 0.9  # vehicle 3 flew, then landed and disarmed
    assert forward[1][-1, 2] > 0.6 and forward[2][-1, -1] == 0.0  # 1 took off late; 2 is disarmed
