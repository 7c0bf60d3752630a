"""Lockstep pairing of one simulated vehicle (sim.World) with its flight stack (flightstack.FlightStack).

Per control period: the flight stack turns the samples of the last period into motor voltages, then the
world integrates one period with those voltages held and returns the next samples. Physics never runs
ahead of the controller, so a run is a pure function of its seed and parameters.
"""

import numpy as np

from flightstack.config import CONTROL_PERIOD
from flightstack.onboard import FlightStack
from flightstack.params import ParamRegistry
from sim.world import PowerSample, SensorBatch, World

CONTROL_PERIOD_NS = int(round(CONTROL_PERIOD * 1e9))


class LockstepVehicle:
    def __init__(self, seed: int | np.random.SeedSequence = 0, registry: ParamRegistry | None = None,
                 world: World | None = None):
        self.world = world or World(seed)
        self.stack = FlightStack(registry)
        self.batch: SensorBatch = self.world.advance(np.zeros(4), CONTROL_PERIOD_NS)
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
        b = self.batch
        gyro = b.imu[-1].gyro if len(b.imu) == 1 else np.mean([s.gyro for s in b.imu], axis=0)
        accel = b.imu[-1].accel if len(b.imu) == 1 else np.mean([s.accel for s in b.imu], axis=0)
        if not use_external:
            pose = b.pose[-1] if b.pose else None
        elif external_pose is not None and (self.last_pose_ns is None or external_pose.time_ns > self.last_pose_ns):
            pose = external_pose
        else:
            pose = None
        if pose is not None:
            self.last_pose_ns = pose.time_ns
        self.pose, self.pose_external = pose, use_external
        self.power = b.power[-1] if b.power else None
        if self.power is not None:
            self.stack.power_sample(self.power.voltage, self.power.current)
        self.volts = self.stack.step(
            gyro, accel, b.rotors[-1].speeds,
            pose.position if pose else None, pose.attitude if pose else None,
            pose.variance if use_external and pose is not None else None,
        )
        self.batch = self.world.advance(self.volts, CONTROL_PERIOD_NS)


def compile_kernels() -> None:
    """Fly a throwaway vehicle for half a second so numba compiles (or loads from its cache) every kernel
    of the loop: timings taken afterwards measure flight, not compilation (tens of seconds when cold)."""
    from flightstack.mission import ItemKind, MissionItem

    v = LockstepVehicle(np.random.SeedSequence(0))
    for k in range(50):
        if k == 5:
            v.stack.start_mission([MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, 1.0), 0.0)])
        v.step()
