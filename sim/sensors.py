"""Sensor models of the world side: IMU in its own frame K_s (section 2.4.2), the positioning system's
position and attitude (a simple stand-in until the sensor-unit model of chapter 3), and rotor tachometers.

Noise: Table 2.7 gives noise "ranges", not standard deviations. We read a range r as the band that holds
99.7 % of the samples: Gaussian noise with sigma = r / 3. Biases: Table 2.7's magnitudes, each axis with a
sign drawn from the seed, constant over a run (the thesis: "an offset that changes slowly").
Every sensor draws from its own numpy Generator, so adding a sensor does not change another's noise.

The readings are compiled functions of the true state and a standard-normal noise vector; `SensorSuite`
holds the constants and the noise sources.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from frames.rotations import cross, euler_from_quat, rot_body_to_world, rot_from_quat
from packing.layout import Layout
from sim.dynamics import OMEGA, POS, QUAT, ROTORS, VEL
from sim.fma import transposed_times
from sim.vehicle_model import GRAVITY

DEG = math.pi / 180.0


class ImuSpec(NamedTuple):
    """Inertial sensor: rate, mounting (A_s, p_s) and Table 2.7 errors, per sensor axis."""

    rate_hz: float = 100.0
    mount_rpy: tuple = (0.03, -0.02, math.pi / 4)  # A_s as roll, pitch, yaw (rad): a 45 deg turned, tilted board
    mount_pos: tuple = (0.04, -0.03, 0.05)  # p_s, m: the board sits off the CoG, above it
    gyro_bias: float = 0.4 * DEG  # rad/s per axis
    gyro_noise_range: float = 2.0 * DEG  # rad/s
    accel_bias: float = 0.03  # m/s^2 per axis
    accel_noise_range: tuple = (1.0, 1.0, 0.1)  # m/s^2, sensor x, y, z


class PositioningSpec(NamedTuple):
    """External positioning system (position and RPY attitude in K_E), Table 2.7."""

    rate_hz: float = 50.0
    position_noise_range: float = 0.02  # m
    attitude_noise_range: float = 2.0 * DEG  # rad


class TachometerSpec(NamedTuple):
    """Rotor speed telemetry of the ESCs (Table 2.3 marks Omega as measured; the thesis gives no noise)."""

    rate_hz: float = 100.0
    noise_std: float = 2.0  # rad/s, about 0.6 % of hover speed


class ImuSample(NamedTuple):
    time_ns: int
    gyro: np.ndarray  # rad/s in K_s
    accel: np.ndarray  # specific force, m/s^2 in K_s (reads +g along the up axis at rest)


class PoseSample(NamedTuple):
    time_ns: int
    position: np.ndarray  # m in K_E
    attitude: np.ndarray  # roll, pitch, yaw (rad), yaw in [-pi, pi)


class RotorSample(NamedTuple):
    time_ns: int
    speeds: np.ndarray  # rad/s


#: Vectors a NoiseSource draws at once.
NOISE_BLOCK = 4096


class NoiseSource:
    """Standard-normal vectors of a fixed size from one seeded Generator, drawn in blocks for speed: its user
    (sim/fleet.py) keeps the block and takes the vectors in order, and asks for the next block when it is used up."""

    def __init__(self, rng: np.random.Generator, size: int, block: int = NOISE_BLOCK):
        self._rng = rng
        self.size = size
        self.block = block

    def fill(self, out: np.ndarray) -> None:
        """Draw the next block into out, (block, size) C-contiguous."""
        if out.shape != (self.block, self.size):
            raise ValueError(f"a block is {(self.block, self.size)}, not {out.shape}")
        self._rng.standard_normal(out=out)


#: The noise standard deviations passed to the compiled readings: gyro (rad/s), accelerometer per sensor axis
#: (m/s^2), position (m), attitude (rad), tachometer (rad/s).
STD = Layout([("gyro", 1), ("accel", 3), ("position", 1), ("attitude", 1), ("tachometer", 1)], size=7)
STD_GYRO, STD_ACCEL, STD_POS, STD_ATT, STD_TACH = (STD.start(name) for name in STD)
#: The IMU's constant biases: gyro (rad/s), then accelerometer (m/s^2), K_s.
BIASES = Layout([("gyro", 3), ("accel", 3)], size=6)
_GYRO_BIAS, _ACCEL_BIAS = BIASES["gyro"], BIASES["accel"]


@njit(cache=True)
def specific_force_at(x, accel_world, omega_dot, mount_rot, mount_pos):
    """Noise-free accelerometer reading in K_s: A_s^T (a + beta x p_s + omega x (omega x p_s) + R_t^T G).

    This is (2.61)-(2.62) with the sign a real accelerometer has: at rest it reads +g along body up.
    (The thesis's (2.61) subtracts R_t^T G, i.e. reads -g at rest; (2.64) on board is adapted to match.)
    """
    r = rot_from_quat(x[QUAT])
    omega = x[OMEGA]
    a_body = transposed_times(r, accel_world)
    gravity_body = r[2, :] * GRAVITY  # R_t^T (0, 0, g)
    lever = cross(omega_dot, mount_pos) + cross(omega, cross(omega, mount_pos))
    return transposed_times(mount_rot, a_body + lever + gravity_body)


@njit(cache=True)
def imu_reading(x, dx, mount_rot, mount_pos, biases, std, noise):
    """(gyro, accel) in K_s. dx: state derivative now; biases: gyro (3) then accel (3); noise: 6 N(0,1)."""
    gyro = transposed_times(mount_rot, x[OMEGA]) + biases[_GYRO_BIAS] + std[STD_GYRO] * noise[0:3]
    accel = specific_force_at(x, dx[VEL], dx[OMEGA], mount_rot, mount_pos) + biases[_ACCEL_BIAS]
    for i in range(3):
        accel[i] += std[STD_ACCEL + i] * noise[3 + i]
    return gyro, accel


@njit(cache=True)
def pose_reading(x, std, noise):
    """(position, roll-pitch-yaw) of the CoG in K_E with white noise, yaw wrapped to [-pi, pi) (2.54)."""
    pos = x[POS] + std[STD_POS] * noise[0:3]
    att = euler_from_quat(x[QUAT]) + std[STD_ATT] * noise[3:6]
    att[2] = (att[2] + math.pi) % (2.0 * math.pi) - math.pi
    return pos, att


@njit(cache=True)
def tachometer_reading(x, std, noise):
    """Rotor speeds (rad/s) with white noise."""
    return x[ROTORS] + std[STD_TACH] * noise


class SensorSuite:
    """Constants and noise sources of one vehicle's sensors."""

    def __init__(self, imu: ImuSpec, positioning: PositioningSpec, tachometer: TachometerSpec,
                 seed: np.random.SeedSequence):
        imu_seq, pos_seq, tach_seq = seed.spawn(3)
        imu_rng = np.random.default_rng(imu_seq)
        self.imu, self.positioning, self.tachometer = imu, positioning, tachometer
        self.mount_rot = rot_body_to_world(*imu.mount_rpy)
        self.mount_pos = np.asarray(imu.mount_pos, dtype=float)
        signs = imu_rng.choice([-1.0, 1.0], size=6)
        self.gyro_bias = signs[:3] * imu.gyro_bias
        self.accel_bias = signs[3:] * imu.accel_bias
        self.biases = np.concatenate([self.gyro_bias, self.accel_bias])
        self.std = STD.pack(gyro=imu.gyro_noise_range / 3.0, accel=np.asarray(imu.accel_noise_range, dtype=float) / 3.0,
                            position=positioning.position_noise_range / 3.0,
                            attitude=positioning.attitude_noise_range / 3.0, tachometer=tachometer.noise_std)
        self.imu_noise = NoiseSource(imu_rng, 6)
        self.pose_noise = NoiseSource(np.random.default_rng(pos_seq), 6)
        self.tach_noise = NoiseSource(np.random.default_rng(tach_seq), 4)
