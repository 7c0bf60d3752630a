"""A vehicle's flight stack runs the same numbers alone and as a row of a FleetStack of any size, in any position,
whatever the other rows fly (parameters, controllers, missions, arming, landing)."""

import numpy as np
import pytest

from flightstack.fleet import FLEET_INPUTS, FleetStack
from flightstack.mission import ItemKind, MissionItem, Pentagon
from flightstack.onboard import FlightStack
from flightstack.params import ParamRegistry
from quadstack.lockstep import CONTROL_PERIOD_NS, LockstepFleet, LockstepVehicle, samples_to_inputs
from sim.world import World

STEPS = 1000  # 10 s
PENTAGON = Pentagon().items((0.0, 0.0), 1.0)
HOP = [MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 0.6), 0.0), MissionItem(ItemKind.LAND, (0.0, 0.0, 0.0), 0.0, 7)]
CLIMB = [MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.0), 0.0), MissionItem.waypoint(0.3, 0.2, 1.2, 0.0, 3)]


def _pentagon(k, stack):
    if k == 100:
        stack.start_mission(PENTAGON)
    if k == 500:
        stack.params.set("REF_TF_POS", 0.6)  # in flight: the row is repacked


def _mu_armed_later(k, stack):
    if k == 250:
        stack.start_mission(CLIMB)


def _armed_then_disarmed(k, stack):
    if k == 100:
        stack.arm()
    if k == 300:
        stack.disarm()


def _hop_and_land(k, stack):
    if k == 100:
        stack.start_mission(HOP)


#: name: (seed, parameters, script called before each step k)
VEHICLES = {
    "pentagon": (11, {}, _pentagon),
    "mu": (12, {"CTRL_TYPE": 1}, _mu_armed_later),
    "idle": (13, {"BS_POS_A1": 1.0, "BS_ATT_A1": 12.0, "MOT_V_IDLE": 2.5}, _armed_then_disarmed),
    "landing": (14, {"BS_POS_A2": 0.6, "LND_SPEED": 0.4}, _hop_and_land),
}


def _registry(params: dict) -> ParamRegistry:
    r = ParamRegistry()
    for name, value in params.items():
        r.set(name, value)
    return r


def _record(stack, world, volts, log) -> None:
    log.append(np.concatenate([world.state, volts, stack.estimator.out.ravel(), stack.prefilter.state.ravel(),
                               [stack.armed, stack.params.armed]]))


def _fly_alone(name: str) -> np.ndarray:
    seed, params, script = VEHICLES[name]
    v = LockstepVehicle(np.random.SeedSequence(seed), _registry(params))
    log = []
    for k in range(STEPS):
        script(k, v.stack)
        v.step()
        _record(v.stack, v.world, v.volts, log)
    return np.array(log)


def _fly_fleet(names: list[str], fillers: dict[int, int]) -> dict[str, np.ndarray]:
    """The vehicles `names` in one fleet, in that order, with default vehicles (seed by row) flying the pentagon
    from step 150 at the rows of `fillers`; one FleetStack.step per period."""
    size = len(names) + len(fillers)
    fleet = FleetStack(size)
    order = iter(names)
    rows = []  # (name or None, stack, world, script)
    for row in range(size):
        if row in fillers:
            rows.append((None, FlightStack(None, fleet), World(np.random.SeedSequence(fillers[row])),
                         lambda k, s: s.start_mission(PENTAGON) if k == 150 else None))
        else:
            name = next(order)
            seed, params, script = VEHICLES[name]
            rows.append((name, FlightStack(_registry(params), fleet), World(np.random.SeedSequence(seed)), script))
    samples = [world.advance_period(np.zeros(4), CONTROL_PERIOD_NS).copy() for _, _, world, _ in rows]
    logs = {name: [] for name in names}
    for k in range(STEPS):
        for (_, stack, _, script), period in zip(rows, samples):
            script(k, stack)
            samples_to_inputs(period, fleet.inputs[stack.row])
        fleet.step()
        for i, (name, stack, world, _) in enumerate(rows):
            volts = fleet.volts[stack.row].copy()
            samples[i] = world.advance_period(volts, CONTROL_PERIOD_NS).copy()
            if name is not None:
                _record(stack, world, volts, logs[name])
    return {name: np.array(log) for name, log in logs.items()}


@pytest.fixture(scope="module")
def alone() -> dict[str, np.ndarray]:
    return {name: _fly_alone(name) for name in VEHICLES}


def test_each_vehicle_does_what_its_script_asks(alone):
    """The scenarios are what they claim: the pentagon and the mu vehicle fly, the idling one idles at its
    MOT_V_IDLE and is disarmed, the hopping one lands and disarms itself (and its registry)."""
    z, volts, armed = 2, slice(17, 21), -2
    assert alone["pentagon"][-1, z] > 2.0 and alone["pentagon"][-1, armed] == 1
    assert alone["mu"][249, z] < 0.2 and alone["mu"][-1, z] > 0.8
    idle = alone["idle"]
    assert np.all(idle[150:300, volts] == 2.5) and np.all(idle[300:, volts] == 0.0) and idle[-1, armed] == 0
    landing = alone["landing"]
    assert landing[:, z].max() > 0.5 and landing[-1, z] < 0.2
    assert landing[-1, armed] == 0 and landing[-1, -1] == 0  # the stack and its registry disarmed on landing
    assert np.all(landing[-1, volts] == 0.0)


@pytest.mark.parametrize("names, fillers", [
    (["pentagon", "mu", "idle", "landing"], {}),
    (["landing", "idle", "mu", "pentagon"], {}),
    (["mu", "landing", "pentagon", "idle"], {0: 21, 2: 22, 5: 23}),
])
def test_a_vehicle_in_a_fleet_runs_bit_for_bit_as_alone(alone, names, fillers):
    """Every row equals its vehicle flown alone, whatever the fleet's size, the row's position and the others'
    parameters (CTRL_TYPE 0 and 1, different gains), missions, arming and landing."""
    flown = _fly_fleet(names, fillers)
    for name in names:
        np.testing.assert_array_equal(flown[name], alone[name], err_msg=name)


def test_a_parameter_change_marks_only_the_rows_of_its_registry():
    fleet = FleetStack(3)
    shared = ParamRegistry()
    stacks = [FlightStack(ParamRegistry(), fleet), FlightStack(shared, fleet), FlightStack(shared, fleet)]
    stacks[0].params.set("WPT_RADIUS", 0.2)
    assert fleet.dirty == {0}
    fleet.step()
    assert fleet.dirty == set()
    shared.set("MOT_V_IDLE", 2.0)
    assert fleet.dirty == {1, 2}
    fleet.step()
    for s in stacks[1:]:
        s.arm()
    fleet.inputs[:, FLEET_INPUTS.start("has_pose")] = 1.0
    fleet.step()
    np.testing.assert_array_equal(fleet.volts[1:], 2.0)  # armed, no mission: the new idle voltage
    assert np.all(fleet.volts[0] == 0.0)


def test_handles_of_one_fleet_stepped_one_by_one_run_as_alone(alone):
    """The vehicles of one LockstepFleet, each stepped on its own (LockstepVehicle.step runs its rows alone), fly
    as their vehicles alone; one mission is long enough to move the fleet's item pool."""
    fleet = LockstepFleet(len(VEHICLES) + 1)
    long = fleet.add(np.random.SeedSequence(99))
    vehicles = {name: (fleet.add(np.random.SeedSequence(seed), _registry(params)), [])
                for name, (seed, params, _) in VEHICLES.items()}
    for k in range(STEPS):
        if k == 120:
            long.stack.start_mission([MissionItem.waypoint(0.0, 0.0, 1.0 + j / 1000, 0.0) for j in range(200)])
        long.step()
        for name, (v, log) in vehicles.items():
            VEHICLES[name][2](k, v.stack)
            v.step()
            _record(v.stack, v.world, v.volts, log)
    assert len(fleet.stacks.pool) > 64
    for name, (_, log) in vehicles.items():
        np.testing.assert_array_equal(np.array(log), alone[name], err_msg=name)
