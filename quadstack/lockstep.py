"""Lockstep pairing of simulated vehicles (rows of a sim.fleet.FleetWorld) with their flight stacks (rows of a
flightstack.fleet.FleetStack).

Per control period: every flight stack turns the samples of the last period (its row of sim.fleet.SAMPLES, copied
into flightstack.fleet.FLEET_INPUTS) into motor voltages in one compiled call, then every world integrates one
period with those voltages held, in one compiled call, and writes the next samples. Physics never runs ahead of
the controller, so a run is a pure function of its seed and parameters, and a vehicle's rows do not depend on the
other vehicles': a vehicle alone (a `LockstepVehicle`, a fleet of one) flies bit for bit as it does in any fleet.
"""

import time

import numpy as np

from flightstack import fleet as stack_rows
from flightstack.config import CONTROL_PERIOD
from flightstack.fleet import FleetStack
from flightstack.onboard import FlightStack
from flightstack.params import ParamRegistry
from sim.fleet import SAMPLES, FleetWorld
from sim.sensors import PoseSample
from sim.world import PowerSample, World

CONTROL_PERIOD_NS = int(round(CONTROL_PERIOD * 1e9))

#: The world's SAMPLES columns copied into the flight stack's FLEET_INPUTS columns of the same name.
_COPIED = ("gyro", "accel", "rotor_speeds", "pose_position", "pose_attitude", "has_pose", "power_voltage",
           "power_current", "has_power")
_FROM = np.concatenate([np.arange(SAMPLES[name].start, SAMPLES[name].stop) for name in _COPIED])
_TO = np.concatenate([np.arange(stack_rows.FLEET_INPUTS[name].start, stack_rows.FLEET_INPUTS[name].stop)
                      for name in _COPIED])
_POSE_POS, _POSE_ATT = SAMPLES["pose_position"], SAMPLES["pose_attitude"]
_POSE_TIME, _HAS_POSE, _POWER_VOLTAGE, _POWER_CURRENT, _POWER_TIME, _HAS_POWER = (
    SAMPLES.start(name) for name in ("pose_time_ns", "has_pose", "power_voltage", "power_current", "power_time_ns",
                                     "has_power"))
_IN_POSE = stack_rows.FLEET_INPUTS.span("pose_position", "pose_attitude")
_IN_VARIANCE, _IN_HAS_POSE = stack_rows.IN_POSE_VARIANCE, stack_rows.IN_HAS_POSE


def samples_to_inputs(samples: np.ndarray, inputs: np.ndarray) -> None:
    """The worlds' SAMPLES rows (N, SAMPLES.size) or one row into the flight stacks' FLEET_INPUTS rows: the columns
    of the same name, the pose's variances NaN (the positioning system's: the parameters' values)."""
    inputs[..., _TO] = samples[..., _FROM]
    inputs[..., _IN_VARIANCE] = np.nan


class LockstepFleet:
    """Up to `capacity` vehicles in lockstep: `add` them, then `step()` moves every one a control period.

    worlds: the FleetWorld (adopted when given, e.g. a lone World's); stacks: the FleetStack; vehicles: the
    LockstepVehicle handles, by row. fed: the SAMPLES rows the flight stacks were given in the last step.
    """

    def __init__(self, capacity: int, worlds: FleetWorld | None = None):
        self.worlds = FleetWorld(capacity) if worlds is None else worlds
        self.stacks = FleetStack(capacity)
        self.vehicles: list[LockstepVehicle] = []
        self.fed = np.zeros((0, SAMPLES.size))
        self.world_wall_s = 0.0  # wall seconds spent in the worlds' advance
        self.last_pose_ns = np.full(capacity, -1, dtype=np.int64)  # per row: the last pose fed (ns), -1: none yet
        self.external = np.zeros(capacity, dtype=bool)  # per row: poses over MAVLink (LockstepVehicle.use_external)
        self._external: set[int] = set()  # the rows of `external`

    def __len__(self) -> int:
        return len(self.vehicles)

    def add(self, seed: int | np.random.SeedSequence = 0, registry: ParamRegistry | None = None,
            world: World | None = None, **world_args) -> "LockstepVehicle":
        """A vehicle: `world` (a row of this fleet's worlds) or a new World(seed, **world_args) in the fleet, and
        a FlightStack on `registry`."""
        return LockstepVehicle(seed, registry, world, fleet=self, **world_args)

    def _attach(self, vehicle: "LockstepVehicle") -> None:
        if vehicle.world.row != len(self.vehicles) or vehicle.stack.row != len(self.vehicles):
            raise ValueError("a fleet's vehicles take its worlds' and stacks' rows in the order they are added")
        self.vehicles.append(vehicle)
        self.fed = np.concatenate([self.fed, np.full((1, SAMPLES.size), np.nan)])

    def step(self, rows: np.ndarray | None = None) -> None:
        """One control period of every vehicle (or of the rows `rows`): the flight stacks, then the worlds."""
        n = len(self.vehicles)
        if rows is None:
            fed = self.fed = self.worlds.samples.copy()  # the stacks keep some of their inputs: views of this copy
            inputs = self.stacks.inputs[:n]
            samples_to_inputs(fed, inputs)
            internal = (fed[:, _HAS_POSE] == 1.0) & ~self.external[:n]
            self.last_pose_ns[:n][internal] = fed[internal, _POSE_TIME]
            for r in self._external:
                self.vehicles[r]._feed_external(inputs[r])
            self.stacks.step()
            start = time.perf_counter()
            self.worlds.advance(self.stacks.volts[:n], CONTROL_PERIOD_NS)
            self.world_wall_s += time.perf_counter() - start
            return
        for r in rows:
            self.fed[r] = self.worlds.samples[r]
            inputs = self.stacks.inputs[r]
            samples_to_inputs(self.fed[r], inputs)
            if self.external[r]:
                self.vehicles[r]._feed_external(inputs)
            elif self.fed[r, _HAS_POSE] == 1.0:
                self.last_pose_ns[r] = self.fed[r, _POSE_TIME]
        self.stacks.step(rows)
        for r in rows:
            self.vehicles[r].world.advance_period(self.stacks.volts[r], CONTROL_PERIOD_NS)


class LockstepVehicle:
    """One vehicle of a LockstepFleet: its World, its FlightStack and what it was fed in the last step. Built
    alone (no `fleet`), it is a fleet of one (of `world`'s FleetWorld when given) and `step()` steps it."""

    def __init__(self, seed: int | np.random.SeedSequence = 0, registry: ParamRegistry | None = None,
                 world: World | None = None, fleet: LockstepFleet | None = None, **world_args):
        if fleet is None:
            world = world or World(seed, **world_args)
            fleet = LockstepFleet(1, worlds=world.fleet)
        elif world is None:
            world = World(seed, fleet=fleet.worlds, **world_args)
        self.fleet, self.world, self.row = fleet, world, world.row
        self.stack = FlightStack(registry, fleet.stacks)
        fleet._attach(self)
        self._rows = np.array([self.row], dtype=np.int64)
        self.pose_external = False  # whether the poses come over MAVLink rather than the positioning system
        self.external_pose = None  # the latest pose that arrived over MAVLink (ExternalPose), None before the first
        self._external_fed = None  # the external pose fed in the last step, None if none
        world.advance_period(np.zeros(4), CONTROL_PERIOD_NS)

    @property
    def time_ns(self) -> int:
        return self.world.time_ns

    @property
    def last_pose_ns(self) -> int | None:
        """Time of the last pose the flight stack was given (ns), None before the first."""
        t = int(self.fleet.last_pose_ns[self.row])
        return None if t < 0 else t

    @property
    def volts(self) -> np.ndarray:
        """The motor voltages (V) the flight stack commanded in the last step (a view)."""
        return self.fleet.stacks.volts[self.row]

    @property
    def pose(self):
        """The pose fed in the last step (PoseSample, or the ExternalPose), None if none."""
        if self.pose_external:
            return self._external_fed
        s = self.fleet.fed[self.row]
        return PoseSample(int(s[_POSE_TIME]), s[_POSE_POS], s[_POSE_ATT]) if s[_HAS_POSE] == 1.0 else None

    @property
    def power(self) -> PowerSample | None:
        """The power-module sample fed in the last step, if any."""
        s = self.fleet.fed[self.row]
        return PowerSample(int(s[_POWER_TIME]), float(s[_POWER_VOLTAGE]), float(s[_POWER_CURRENT])) \
            if s[_HAS_POWER] == 1.0 else None

    def use_external(self, external: bool, pose=None) -> None:
        """Take the poses from MAVLink (POS_SOURCE = 1) instead of the simulated positioning system: `pose` is the
        latest that arrived (time_ns, position, attitude in K_E, variance or None), None before the first; each
        is fed once."""
        self.pose_external, self.external_pose = external, pose
        self.fleet.external[self.row] = external
        (self.fleet._external.add if external else self.fleet._external.discard)(self.row)

    def _feed_external(self, inputs: np.ndarray) -> None:
        """Replace the simulated pose of this step's FLEET_INPUTS row by the external pose, if a new one came."""
        pose = self.external_pose
        if pose is not None and (self.last_pose_ns is None or pose.time_ns > self.last_pose_ns):
            inputs[_IN_POSE] = np.concatenate([pose.position, pose.attitude])
            inputs[_IN_VARIANCE] = np.nan if pose.variance is None else pose.variance
            inputs[_IN_HAS_POSE] = 1.0
            self._external_fed = pose
            self.fleet.last_pose_ns[self.row] = pose.time_ns
        else:
            inputs[_IN_HAS_POSE] = 0.0
            self._external_fed = None

    def step(self, use_external: bool = False, external_pose=None) -> None:
        """One control period of this vehicle alone (its fleet's other vehicles stand still). With use_external,
        the simulated positioning system is replaced by external_pose (see use_external)."""
        self.use_external(use_external, external_pose)
        self.fleet.step(self._rows)


def compile_kernels() -> None:
    """Fly a throwaway vehicle for half a second so numba compiles (or loads from its cache) every kernel
    of the loop: timings taken afterwards measure flight, not compilation (tens of seconds when cold)."""
    from flightstack.mission import ItemKind, MissionItem

    fleet = LockstepFleet(2)
    v = fleet.add(np.random.SeedSequence(0))
    fleet.add(np.random.SeedSequence(1))
    for k in range(50):
        if k == 5:
            v.stack.start_mission([MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.0), 0.0)])
        v.step()
        fleet.step()
