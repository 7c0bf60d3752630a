"""Lockstep pairing of simulated vehicles (sim.World rows of a sim.fleet.FleetWorld) with their flight stacks
(flightstack.FlightStack).

Per control period: the flight stack turns the samples of the last period (a row of sim.fleet.SAMPLES) into
motor voltages, then the world integrates one period with those voltages held and writes the next samples.
Physics never runs ahead of the controller, so a run is a pure function of its seed and parameters.
`LockstepVehicle` is one vehicle; `LockstepFleet` steps N, their worlds in one compiled call.
"""

import time

import numpy as np

from flightstack.config import CONTROL_PERIOD
from flightstack.onboard import FlightStack
from flightstack.params import ParamRegistry
from sim.fleet import SAMPLES, FleetWorld
from sim.sensors import PoseSample
from sim.world import PowerSample, World

CONTROL_PERIOD_NS = int(round(CONTROL_PERIOD * 1e9))

_GYRO, _ACCEL, _ROTORS, _POSE_POS, _POSE_ATT = (SAMPLES[name] for name in ("gyro", "accel", "rotor_speeds",
                                                                        "pose_position", "pose_attitude"))
_POSE_TIME, _HAS_POSE, _POWER_VOLTAGE, _POWER_CURRENT, _POWER_TIME, _HAS_POWER = (
    SAMPLES.start(name) for name in ("pose_time_ns", "has_pose", "power_voltage", "power_current", "power_time_ns",
                                     "has_power"))


class LockstepVehicle:
    def __init__(self, seed: int | np.random.SeedSequence = 0, registry: ParamRegistry | None = None,
                 world: World | None = None):
        self.world = world or World(seed)
        self.stack = FlightStack(registry)
        self.world.advance_period(np.zeros(4), CONTROL_PERIOD_NS)
        self.volts = np.zeros(4)
        self.last_pose_ns: int | None = None  # time of the last pose the flight stack was given
        self.pose = None  # the pose fed in the last step (PoseSample or ExternalPose), None if none
        self.pose_external = False  # whether that pose came over MAVLink rather than the positioning system
        self.power: PowerSample | None = None  # the power-module sample fed in the last step, if any

    @property
    def time_ns(self) -> int:
        return self.world.time_ns

    def step(self, use_external: bool = False, external_pose=None) -> None:
        """One control period. With use_external, the simulated positioning system is replaced by
        external_pose (time_ns, position, attitude in K_E and variance or None: the latest pose that arrived
        over MAVLink, or None before the first); each external pose is fed once."""
        s = self.world.samples.copy()  # the stack keeps some of its inputs: views of this period's copy
        if not use_external:
            pose = PoseSample(int(s[_POSE_TIME]), s[_POSE_POS], s[_POSE_ATT]) if s[_HAS_POSE] else None
        elif external_pose is not None and (self.last_pose_ns is None or external_pose.time_ns > self.last_pose_ns):
            pose = external_pose
        else:
            pose = None
        if pose is not None:
            self.last_pose_ns = pose.time_ns
        self.pose, self.pose_external = pose, use_external
        self.power = PowerSample(int(s[_POWER_TIME]), float(s[_POWER_VOLTAGE]), float(s[_POWER_CURRENT])) \
            if s[_HAS_POWER] else None
        if self.power is not None:
            self.stack.power_sample(self.power.voltage, self.power.current)
        self.volts = self.stack.step(
            s[_GYRO], s[_ACCEL], s[_ROTORS],
            pose.position if pose else None, pose.attitude if pose else None,
            pose.variance if use_external and pose is not None else None,
        )
        self.world.advance_period(self.volts, CONTROL_PERIOD_NS)


class LockstepFleet:
    """N vehicles in lockstep on the simulated positioning system: per control period each flight stack turns
    its row of SAMPLES into motor voltages, then one FleetWorld.advance moves every world. A vehicle flies as
    it would as a LockstepVehicle with the same seed, registry and world."""

    def __init__(self, capacity: int = 1):
        self.fleet = FleetWorld(capacity)  # the rows' arrays grow past `capacity` by doubling
        self.worlds: list[World] = []
        self.stacks: list[FlightStack] = []
        self.volts = np.zeros((0, 4))  # V, per vehicle: what its stack commanded last
        self.world_wall_s = 0.0  # wall seconds spent in FleetWorld.advance

    def __len__(self) -> int:
        return len(self.stacks)

    @property
    def time_ns(self) -> np.ndarray:
        """Each vehicle's simulated time (N,), ns."""
        return self.fleet.time_ns

    def add(self, seed: int | np.random.SeedSequence = 0, registry: ParamRegistry | None = None,
            **world_args) -> int:
        """A vehicle (its index): a World (sim.world.World's arguments) in the fleet and a FlightStack on
        `registry`; its world samples its first period with the motors off, as a LockstepVehicle's does."""
        world = World(seed, fleet=self.fleet, **world_args)
        world.advance_period(np.zeros(4), CONTROL_PERIOD_NS)
        self.worlds.append(world)
        self.stacks.append(FlightStack(registry))
        self.volts = np.concatenate([self.volts, np.zeros((1, 4))])
        return world.row

    def step(self) -> None:
        """One control period of every vehicle: the flight stacks, then the worlds in one compiled call."""
        self._step_stacks()
        start = time.perf_counter()
        self.fleet.advance(self.volts, CONTROL_PERIOD_NS)
        self.world_wall_s += time.perf_counter() - start

    def _step_stacks(self) -> None:
        """volts <- each flight stack's answer to its row of SAMPLES (a copy: the stacks keep views of it)."""
        samples = self.fleet.samples.copy()
        for k, stack in enumerate(self.stacks):
            s = samples[k]
            if s[_HAS_POWER]:
                stack.power_sample(float(s[_POWER_VOLTAGE]), float(s[_POWER_CURRENT]))
            has_pose = s[_HAS_POSE] != 0.0
            self.volts[k] = stack.step(s[_GYRO], s[_ACCEL], s[_ROTORS], s[_POSE_POS] if has_pose else None,
                                       s[_POSE_ATT] if has_pose else None)


def compile_kernels() -> None:
    """Fly a throwaway vehicle for half a second so numba compiles (or loads from its cache) every kernel
    of the loop: timings taken afterwards measure flight, not compilation (tens of seconds when cold)."""
    from flightstack.mission import ItemKind, MissionItem

    v = LockstepVehicle(np.random.SeedSequence(0))
    for k in range(50):
        if k == 5:
            v.stack.start_mission([MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.0), 0.0)])
        v.step()
