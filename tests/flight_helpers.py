"""Test helpers: ideal (noise-free, bias-free) sensors and a vehicle flown to a hover."""

from flightstack.mission import ItemKind, MissionItem
from quadstack.lockstep import LockstepVehicle
from sim.sensors import ImuSpec, PositioningSpec, TachometerSpec
from sim.world import World


def ideal_world(seed: int = 1) -> World:
    """A world whose sensors are exact: no noise, no bias (the mounting A_s, p_s stays non-trivial)."""
    return World(
        seed,
        imu=ImuSpec(gyro_bias=0.0, gyro_noise_range=0.0, accel_bias=0.0, accel_noise_range=(0.0, 0.0, 0.0)),
        positioning=PositioningSpec(position_noise_range=0.0, attitude_noise_range=0.0),
        tachometer=TachometerSpec(noise_std=0.0),
    )


def fly_to_hover(vehicle: LockstepVehicle, height: float, settle_s: float) -> None:
    """Take off (after 0.1 s on the ground) to `height` above the floor and hold there for settle_s."""
    for _ in range(10):
        vehicle.step()
    vehicle.stack.start_mission([MissionItem(ItemKind.TAKEOFF, (0.0, 0.0, height), 0.0)])
    for _ in range(int(settle_s * 100)):
        vehicle.step()

