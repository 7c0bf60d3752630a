"""Sensor models of the world side: IMU in its own frame K_s (section 2.4.2), the positioning system's
position and attitude (a simple stand-in until the sensor-unit model of chapter 3), and rotor tachometers.

Noise: Table 2.7 gives noise "ranges", not standard deviations. We read a range r as the band that holds
99.7 % of the samples: Gaussian noise with sigma = r / 3. Biases: Table 2.7's magnitudes, each axis with a
sign drawn from the seed, constant over a run (the thesis: "an offset that changes slowly").
Every sensor draws from its own numpy Generator, so adding a sensor does not change another's noise.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from frames.rotations import cross, euler_from_quat, rot_body_to_world, rot_from_quat, wrap_pi
from sim.vehicle_model import GRAVITY

DEG = math.pi / 180.0


class ImuSpec(NamedTuple):
    """Inertial sensor: rates, mounting (A_s, p_s) and Table 2.7 errors, per sensor axis."""

    rate_hz: float = 100.0
    mount_rpy: tuple = (0.03, -0.02, math.pi / 4)  # A_s as roll, pitch, yaw (rad): a 45 deg turned, tilted board
    mount_pos: tuple = (0.04, -0.03, 0.05)  # p_s, m: the board sits off the CoG, above it
    gyro_bias: float = 0.4 * DEG  # rad/s per axis
    gyro_noise_range: float = 2.0 * DEG  # rad/s
    accel_bias: float = 0.03  # m/s^2 per axis
    accel_noise_range: tuple = (1.0, 1.0, 0.1)  # m/s^2, sensor x, y, z

    def mount_rotation(self) -> np.ndarray:
        """A_s: sensor-to-body rotation."""
        return rot_body_to_world(*self.mount_rpy)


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


class NoiseSource:
    """Standard-normal vectors of a fixed size from one seeded Generator, drawn in blocks for speed."""

    def __init__(self, rng: np.random.Generator, size: int, block: int = 4096):
        self._rng = rng
        self._size = size
        self._block = block
        self._buffer = np.empty((0, size))
        self._next = 0

    def draw(self) -> np.ndarray:
        if self._next >= len(self._buffer):
            self._buffer = self._rng.standard_normal((self._block, self._size))
            self._next = 0
        row = self._buffer[self._next]
        self._next += 1
        return row


@njit(cache=True)
def specific_force_at(x, accel_world, omega_dot, mount_rot, mount_pos):
    """Noise-free accelerometer reading in K_s: A_s^T (a + beta x p_s + omega x (omega x p_s) + R_t^T G).

    This is (2.61)-(2.62) with the sign a real accelerometer has: at rest it reads +g along body up.
    (The thesis's (2.61) subtracts R_t^T G, i.e. reads -g at rest; (2.64) on board is adapted to match.)
    """
    r = rot_from_quat(x[6:10])
    omega = x[10:13]
    a_body = r.T @ accel_world
    gravity_body = r[2, :] * GRAVITY  # R_t^T (0, 0, g)
    lever = cross(omega_dot, mount_pos) + cross(omega, cross(omega, mount_pos))
    return mount_rot.T @ (a_body + lever + gravity_body)


@njit(cache=True)
def true_attitude(x):
    """Roll, pitch, yaw (rad) of the state's quaternion."""
    return euler_from_quat(x[6:10])


class Imu:
    """Samples gyro and accelerometer in K_s with biases and noise."""

    def __init__(self, spec: ImuSpec, rng: np.random.Generator):
        self.spec = spec
        self.mount_rot = spec.mount_rotation()
        self.mount_pos = np.asarray(spec.mount_pos, dtype=float)
        signs = rng.choice([-1.0, 1.0], size=6)
        self.gyro_bias = signs[:3] * spec.gyro_bias
        self.accel_bias = signs[3:] * spec.accel_bias
        self._gyro_std = spec.gyro_noise_range / 3.0
        self._accel_std = np.asarray(spec.accel_noise_range, dtype=float) / 3.0
        self._noise = NoiseSource(rng, 6)

    def sample(self, time_ns: int, x: np.ndarray, dx: np.ndarray) -> ImuSample:
        """dx: the state derivative at this instant (gives xi_ddot and omega_dot)."""
        n = self._noise.draw()
        gyro = self.mount_rot.T @ x[10:13] + self.gyro_bias + self._gyro_std * n[:3]
        force = specific_force_at(x, dx[3:6], dx[10:13], self.mount_rot, self.mount_pos)
        accel = force + self.accel_bias + self._accel_std * n[3:]
        return ImuSample(time_ns, gyro, accel)


class Positioning:
    """Position and attitude of the CoG in K_E with white Gaussian noise, no bias (2.54)."""

    def __init__(self, spec: PositioningSpec, rng: np.random.Generator):
        self.spec = spec
        self._pos_std = spec.position_noise_range / 3.0
        self._att_std = spec.attitude_noise_range / 3.0
        self._noise = NoiseSource(rng, 6)

    def sample(self, time_ns: int, x: np.ndarray) -> PoseSample:
        n = self._noise.draw()
        att = true_attitude(x) + self._att_std * n[3:]
        att[2] = wrap_pi(att[2])
        return PoseSample(time_ns, x[0:3] + self._pos_std * n[:3], att)


class Tachometer:
    """Rotor speeds with white Gaussian noise."""

    def __init__(self, spec: TachometerSpec, rng: np.random.Generator):
        self.spec = spec
        self._noise = NoiseSource(rng, 4)

    def sample(self, time_ns: int, x: np.ndarray) -> RotorSample:
        return RotorSample(time_ns, x[13:17] + self.spec.noise_std * self._noise.draw())
