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

from frames.rotations import rot_body_to_world
from packing.layout import Layout
from sim.dynamics import OMEGA, POS, QUAT, ROTORS, VEL
from sim.fma import fma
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
_GYRO_BIAS0, _ACCEL_BIAS0 = BIASES.start("gyro"), BIASES.start("accel")
_POS0, _QUAT0, _OMEGA0, _ROTOR0 = POS.start, QUAT.start, OMEGA.start, ROTORS.start


@njit(cache=True)
def specific_force_at(x, accel_world, omega_dot, mount_rot, mount_pos):
    """Noise-free accelerometer reading in K_s: A_s^T (a + beta x p_s + omega x (omega x p_s) + R_t^T G).

    This is (2.61)-(2.62) with the sign a real accelerometer has: at rest it reads +g along body up.
    (The thesis's (2.61) subtracts R_t^T G, i.e. reads -g at rest; (2.64) on board is adapted to match.)
    """
    out = np.empty(3)
    specific_force_into(x, accel_world, omega_dot, mount_rot, mount_pos, out)
    return out


@njit(cache=True)
def specific_force_into(x, accel_world, omega_dot, mount_rot, mount_pos, out):
    """out (3) <- specific_force_at's reading, in scalar code (no temporaries: the fleet's kernel, sim/fleet.py).

    R_t as frames.rotations.rot_from_quat, the products m^T v as sim.fma.transposed_times (fused).
    """
    qw, qx, qy, qz = x[_QUAT0], x[_QUAT0 + 1], x[_QUAT0 + 2], x[_QUAT0 + 3]
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    a0, a1, a2 = accel_world[0], accel_world[1], accel_world[2]
    b0 = fma(r20, a2, fma(r10, a1, r00 * a0))  # R_t^T a
    b1 = fma(r21, a2, fma(r11, a1, r01 * a0))
    b2 = fma(r22, a2, fma(r12, a1, r02 * a0))
    wx, wy, wz = x[_OMEGA0], x[_OMEGA0 + 1], x[_OMEGA0 + 2]
    dwx, dwy, dwz = omega_dot[0], omega_dot[1], omega_dot[2]
    px, py, pz = mount_pos[0], mount_pos[1], mount_pos[2]
    cx, cy, cz = wy * pz - wz * py, wz * px - wx * pz, wx * py - wy * px  # omega x p_s
    t0 = b0 + ((dwy * pz - dwz * py) + (wy * cz - wz * cy)) + r20 * GRAVITY
    t1 = b1 + ((dwz * px - dwx * pz) + (wz * cx - wx * cz)) + r21 * GRAVITY
    t2 = b2 + ((dwx * py - dwy * px) + (wx * cy - wy * cx)) + r22 * GRAVITY
    for j in range(3):
        out[j] = fma(mount_rot[2, j], t2, fma(mount_rot[1, j], t1, mount_rot[0, j] * t0))


@njit(cache=True)
def imu_reading_into(x, dx, mount_rot, mount_pos, biases, std, noise, gyro, accel):
    """gyro (3, rad/s) and accel (3, m/s^2) <- the readings in K_s. dx: state derivative now; biases: gyro (3)
    then accel (3); noise: 6 N(0,1)."""
    wx, wy, wz = x[_OMEGA0], x[_OMEGA0 + 1], x[_OMEGA0 + 2]
    specific_force_into(x, dx[VEL], dx[OMEGA], mount_rot, mount_pos, accel)
    for j in range(3):
        omega_s = fma(mount_rot[2, j], wz, fma(mount_rot[1, j], wy, mount_rot[0, j] * wx))
        gyro[j] = omega_s + biases[_GYRO_BIAS0 + j] + std[STD_GYRO] * noise[j]
        accel[j] = accel[j] + biases[_ACCEL_BIAS0 + j] + std[STD_ACCEL + j] * noise[3 + j]


@njit(cache=True)
def pose_reading_into(x, std, noise, position, attitude):
    """position (3, m) and attitude (roll-pitch-yaw, rad) <- the CoG's pose in K_E with white noise, yaw wrapped to
    [-pi, pi) (2.54); the angles as frames.rotations.euler_from_quat. noise: 6 N(0,1)."""
    for j in range(3):
        position[j] = x[_POS0 + j] + std[STD_POS] * noise[j]
    w, qx, qy, qz = x[_QUAT0], x[_QUAT0 + 1], x[_QUAT0 + 2], x[_QUAT0 + 3]
    phi = math.atan2(2.0 * (w * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    theta = math.asin(min(1.0, max(-1.0, 2.0 * (w * qy - qz * qx))))
    psi = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    attitude[0] = phi + std[STD_ATT] * noise[3]
    attitude[1] = theta + std[STD_ATT] * noise[4]
    yaw = psi + std[STD_ATT] * noise[5]
    attitude[2] = (yaw + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def tachometer_reading_into(x, std, noise, speeds):
    """speeds (4) <- the rotor speeds (rad/s) with white noise; noise: 4 N(0,1)."""
    for k in range(4):
        speeds[k] = x[_ROTOR0 + k] + std[STD_TACH] * noise[k]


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
