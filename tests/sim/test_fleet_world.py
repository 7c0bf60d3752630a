"""FleetWorld: a vehicle's world runs bit for bit the same alone and in any row of a fleet of any size, whatever
its neighbours' parameters, batteries and sensor rates; a lone World's SensorBatch holds what the fleet's
SAMPLES aggregate."""

import numpy as np
import pytest

from sim import dynamics
from sim.battery import BatterySpec
from sim.fleet import SAMPLES, FleetWorld
from sim.sensors import ImuSpec, PositioningSpec
from sim.vehicle_model import QuadrotorParams, hover_rotor_speed, steady_rotor_voltage
from sim.world import World

PERIOD_NS = 10_000_000
STEPS = 4500  # 45 s: past the first refill of every 100 Hz noise block (4096 vectors)
FLEET = 25


def _spec(k: int) -> dict:
    """Vehicle k's World arguments: every third heavier with a longer arm, every fourth a small 3S pack at half
    charge, every fifth a 400 Hz IMU and a 30 Hz positioning system; each starts 2 m up in its own place."""
    params = QuadrotorParams(mass=1.6, arm=0.25) if k % 3 == 1 else QuadrotorParams()
    p = dynamics.as_params(params)
    x = dynamics.initial_state(p, (0.1 * k, -0.05 * k, 2.0))
    x[dynamics.ROTORS] = hover_rotor_speed(p)
    return {"params": params, "initial_state": x,
            "battery": BatterySpec(cells=3, capacity_ah=0.2, initial_charge=0.5) if k % 4 == 2 else BatterySpec(),
            "imu": ImuSpec(rate_hz=400.0) if k % 5 == 3 else ImuSpec(),
            "positioning": PositioningSpec(rate_hz=30.0) if k % 5 == 3 else PositioningSpec()}


def _volts(k: int, step: int) -> np.ndarray:
    """Vehicle k's motor voltages (V) at a step: about hover, wobbling at its own frequencies, so it rolls,
    pitches, yaws, climbs and sinks."""
    p = _spec(k)["params"]
    hover = steady_rotor_voltage(p, hover_rotor_speed(p))
    t = step * PERIOD_NS * 1e-9
    return hover + 0.2 * np.sin(2 * np.pi * (0.3 + 0.05 * k) * np.array([1.0, 1.3, 1.7, 2.1]) * t)


def _seed(k: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([7, k])


def _fly_fleet(order: list[int], steps: int = STEPS, capacity: int = 1) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """The vehicles `order` (rows in that order, added one by one, the arrays growing) flown together: per
    vehicle its (steps, SAMPLES) and (steps, STATE) arrays."""
    fleet = FleetWorld(capacity)
    worlds = [World(_seed(k), fleet=fleet, **_spec(k)) for k in order]
    samples, states = np.empty((steps, len(order), SAMPLES.size)), np.empty((steps, len(order), dynamics.STATE_SIZE))
    for step in range(steps):
        fleet.advance(np.array([_volts(k, step) for k in order]), PERIOD_NS)
        samples[step], states[step] = fleet.samples, fleet.state
    assert [w.row for w in worlds] == list(range(len(order)))
    return {k: (samples[:, row], states[:, row]) for row, k in enumerate(order)}


def _fly_alone(k: int, steps: int = STEPS) -> tuple[np.ndarray, np.ndarray]:
    world = World(_seed(k), **_spec(k))
    samples, states = np.empty((steps, SAMPLES.size)), np.empty((steps, dynamics.STATE_SIZE))
    for step in range(steps):
        samples[step] = world.advance_period(_volts(k, step), PERIOD_NS)
        states[step] = world.state
    return samples, states


def _assert_identical(a: np.ndarray, b: np.ndarray) -> None:
    """Equal bit for bit: same values, NaN in the same places, same signs of zero."""
    assert a.shape == b.shape
    assert np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.fixture(scope="module")
def in_order():
    return _fly_fleet(list(range(FLEET)))


def test_each_vehicle_of_a_mixed_fleet_flies_as_it_does_alone(in_order):
    """25 vehicles of mixed parameters, batteries and sensor rates, advanced together for 45 s: every row's
    samples and states equal those of the same vehicle flown alone (the vehicles at rows 0 and 24 among them)."""
    for k in (0, 1, 2, 3, FLEET - 1):
        alone = _fly_alone(k)
        _assert_identical(in_order[k][0], alone[0])
        _assert_identical(in_order[k][1], alone[1])


def test_a_vehicle_flies_the_same_in_any_row_and_fleet_size(in_order):
    """The fleet in reverse order (vehicle 0 at row 24, vehicle 24 at row 0), and a fleet of 3 sized up front,
    give every vehicle the samples and states it has in the fleet of 25 in order."""
    reverse = _fly_fleet(list(reversed(range(FLEET))))
    for k in range(FLEET):
        _assert_identical(reverse[k][0], in_order[k][0])
        _assert_identical(reverse[k][1], in_order[k][1])
    small = _fly_fleet([24, 3, 0], capacity=3)
    for k in (24, 3, 0):
        _assert_identical(small[k][0], in_order[k][0])
        _assert_identical(small[k][1], in_order[k][1])


def test_the_fleet_really_is_mixed(in_order):
    """The comparisons above can fail: the vehicles' runs differ, and each row has its own battery: the
    half-charged 3S pack (11.5 V, below the 12 V hover voltage) limits its motors and its vehicle sinks to the
    floor within 3 s, while a full 4S one still hovers there."""
    assert not np.array_equal(in_order[0][1], in_order[5][1])
    power_voltage = SAMPLES.start("power_voltage")
    assert in_order[2][0][-1, power_voltage] < 12.0 < in_order[0][0][-1, power_voltage]
    at_3_s = 300
    assert in_order[2][1][at_3_s, 2] == QuadrotorParams().rest_height and in_order[0][1][:at_3_s, 2].min() > 1.9


def test_a_vehicle_added_to_a_flying_fleet_starts_at_its_own_time_zero():
    """A world added after the others have flown 3 s starts at time 0 and flies as it does alone; the rows
    before it keep theirs (their arrays were copied into the grown ones)."""
    fleet = FleetWorld(2)
    first = [World(_seed(k), fleet=fleet, **_spec(k)) for k in (0, 1)]
    states = {0: [], 1: [], 2: []}
    for step in range(300):
        fleet.advance(np.array([_volts(k, step) for k in (0, 1)]), PERIOD_NS)
        for k in (0, 1):
            states[k].append(first[k].state.copy())
    late = World(_seed(2), fleet=fleet, **_spec(2))
    assert late.time_ns == 0 and fleet.capacity == 4
    for step in range(300, 700):
        fleet.advance(np.array([_volts(0, step), _volts(1, step), _volts(2, step - 300)]), PERIOD_NS)
        for k, world in enumerate((*first, late)):
            states[k].append(world.state.copy())
    assert late.time_ns == 4 * 10**9 and first[0].time_ns == 7 * 10**9
    for k, steps in ((0, 700), (1, 700), (2, 400)):
        _assert_identical(np.array(states[k]), _fly_alone(k, steps)[1])


def test_a_lone_worlds_sensor_batch_holds_every_sample_the_fleet_aggregates():
    """With a 400 Hz IMU, World.advance's batch has four IMU samples a period whose mean is the fleet's gyro and
    accel; its last tachometer sample, its pose (if any) and its power sample are the fleet's; its state too."""
    spec = _spec(3)
    batch_world, fleet_world = World(_seed(3), **spec), World(_seed(3), **spec)
    powers = poses = 0
    for step in range(600):
        batch = batch_world.advance(_volts(3, step), PERIOD_NS)
        s = fleet_world.advance_period(_volts(3, step), PERIOD_NS)
        assert len(batch.imu) == 4 and len(batch.rotors) == 1
        np.testing.assert_array_equal(np.mean([m.gyro for m in batch.imu], axis=0), s[SAMPLES["gyro"]])
        np.testing.assert_array_equal(np.mean([m.accel for m in batch.imu], axis=0), s[SAMPLES["accel"]])
        np.testing.assert_array_equal(batch.rotors[-1].speeds, s[SAMPLES["rotor_speeds"]])
        assert bool(batch.pose) == bool(s[SAMPLES.start("has_pose")])
        if batch.pose:
            poses += 1
            assert batch.pose[-1].time_ns == s[SAMPLES.start("pose_time_ns")]
            np.testing.assert_array_equal(batch.pose[-1].position, s[SAMPLES["pose_position"]])
        assert bool(batch.power) == bool(s[SAMPLES.start("has_power")])
        if batch.power:
            powers += 1
            assert batch.power[-1] == (s[SAMPLES.start("power_time_ns")], s[SAMPLES.start("power_voltage")],
                                       s[SAMPLES.start("power_current")])
        np.testing.assert_array_equal(batch_world.state, fleet_world.state)
    assert powers == 60 and 175 <= poses <= 185  # 10 Hz and 30 Hz over 6 s
    assert batch_world.battery == fleet_world.battery and batch_world.time_ns == fleet_world.time_ns


def test_a_worlds_handles_write_its_row():
    """state is a writable view of the row; setting the battery changes the row's charge, so the next power
    sample sags."""
    fleet = FleetWorld()
    a, b = World(1, fleet=fleet), World(2, fleet=fleet)
    b.state[0] = 1.5
    assert fleet.state[1, 0] == 1.5 and fleet.state[0, 0] == 0.0
    b.battery = b.battery._replace(charge=0.05)
    for _ in range(10):
        fleet.advance(np.zeros((2, 4)), PERIOD_NS)
    volts = fleet.samples[:, SAMPLES.start("power_voltage")]
    assert volts[1] < 14.0 < volts[0] and b.battery.charge == 0.05 and a.battery.charge == 1.0
