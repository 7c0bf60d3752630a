"""The state estimator of Fig. 2.2: EKF1 -> body rates and angular acceleration -> a_t -> EKF2.

Each 10 ms step: predict both filters with the previous step's inputs (2.58), update with a positioning
sample when one arrived (the positioning system runs at its own rate), then form the outputs that the
controller needs (Table 2.3): eta, eta_dot, xi, xi_dot, plus the biases.
"""

from typing import NamedTuple

import numpy as np
from numba import njit

from flightstack.estimation.accel_transform import transformed_acceleration
from flightstack.estimation.differentiator import differentiator_step
from flightstack.estimation.ekf import ekf1_matrices, ekf2_matrices, predict, update_position_block
from frames.rotations import body_to_rates, rot_body_to_world


class EstimatorConfig(NamedTuple):
    dt: float  # s
    mount_rot: np.ndarray  # A_s
    mount_pos: np.ndarray  # p_s, m
    gyro_nsd: float
    gyro_bias_nsd: float
    att_msd: float
    acc_nsd: np.ndarray  # per sensor axis
    acc_bias_nsd: float
    vel_nsd: float
    pos_msd: float
    lipschitz: float


class EstimatorState(NamedTuple):
    """Both filters, the differentiator and the inputs held for the next prediction."""

    x1: np.ndarray  # eta (rad), gyro bias in K_s (rad/s)
    p1: np.ndarray
    x2: np.ndarray  # v in K_h (m/s), accel bias in K_s (m/s^2), xi in K_E (m)
    p2: np.ndarray
    red: np.ndarray  # differentiator state (3, 2)
    gyro: np.ndarray  # last gyro sample (K_s)
    accel_t: np.ndarray  # last a_t (K_h)
    omega: np.ndarray  # last omega_e (K_h)


class Estimate(NamedTuple):
    attitude: np.ndarray  # eta, rad (yaw continuous, not wrapped)
    attitude_rate: np.ndarray  # eta_dot, rad/s
    omega: np.ndarray  # omega_e in K_h, rad/s
    beta: np.ndarray  # angular acceleration in K_h, rad/s^2
    position: np.ndarray  # xi, m
    velocity: np.ndarray  # xi_dot in K_E, m/s
    velocity_body: np.ndarray  # v in K_h, m/s
    gyro_bias: np.ndarray  # K_s, rad/s
    accel_bias: np.ndarray  # K_s, m/s^2
    accel_t: np.ndarray  # a_t, m/s^2


def initial_state(position, attitude, p0_att, p0_gyro_bias, p0_vel, p0_acc_bias, p0_pos) -> EstimatorState:
    """Filters started at a first positioning sample, at rest, with zero biases."""
    x1 = np.concatenate([np.asarray(attitude, float), np.zeros(3)])
    p1 = np.diag([p0_att**2] * 3 + [p0_gyro_bias**2] * 3)
    x2 = np.concatenate([np.zeros(6), np.asarray(position, float)])
    p2 = np.diag([p0_vel**2] * 3 + [p0_acc_bias**2] * 3 + [p0_pos**2] * 3)
    return EstimatorState(x1, p1, x2, p2, np.full((3, 2), np.nan), np.full(3, np.nan), np.zeros(3), np.zeros(3))


@njit(cache=True)
def estimator_step(s, gyro, accel, has_pose, pose_pos, pose_att, c):
    """One step of Fig. 2.2. Returns (new EstimatorState, Estimate)."""
    x1, p1, x2, p2 = s.x1, s.p1, s.x2, s.p2
    primed = not np.isnan(s.gyro[0])
    if primed:
        x1b, a1, q1 = ekf1_matrices(x1, s.gyro, c.mount_rot, c.dt, c.gyro_nsd, c.gyro_bias_nsd)
        x1, p1 = predict(x1b, p1, a1, q1)
        rot_prev = rot_body_to_world(s.x1[0], s.x1[1], s.x1[2])
        x2b, a2, q2 = ekf2_matrices(x2, s.accel_t, s.omega, rot_prev, c.mount_rot, c.dt,
                                    c.acc_nsd, c.acc_bias_nsd, c.vel_nsd)
        x2, p2 = predict(x2b, p2, a2, q2)
    if has_pose:
        x1, p1, _ = update_position_block(x1, p1, pose_att, 0, c.att_msd**2, True)
        x2, p2, _ = update_position_block(x2, p2, pose_pos, 6, c.pos_msd**2, False)

    omega = c.mount_rot @ (gyro - x1[3:6])
    red = differentiator_step(s.red, omega, c.lipschitz, c.dt)
    beta = red[:, 1].copy()
    rot = rot_body_to_world(x1[0], x1[1], x1[2])
    accel_t = transformed_acceleration(accel, omega, beta, rot, c.mount_rot, c.mount_pos)

    att_rate = body_to_rates(x1[0], x1[1]) @ omega
    est = (x1[0:3].copy(), att_rate, omega, beta, x2[6:9].copy(), rot @ x2[0:3], x2[0:3].copy(),
           x1[3:6].copy(), x2[3:6].copy(), accel_t)
    new_state = (x1, p1, x2, p2, red, gyro.copy(), accel_t, omega)
    return new_state, est


class StateEstimator:
    """Thin stateful wrapper around `estimator_step`; starts at the first positioning sample."""

    def __init__(self, config: EstimatorConfig, p0: tuple[float, float, float, float, float]):
        self.config = config
        self._p0 = p0
        self.state: EstimatorState | None = None
        self.estimate: Estimate | None = None

    @property
    def ready(self) -> bool:
        return self.estimate is not None

    def step(self, gyro, accel, pose_position=None, pose_attitude=None) -> Estimate | None:
        has_pose = pose_position is not None
        if self.state is None:
            if not has_pose:
                return None
            self.state = initial_state(pose_position, pose_attitude, *self._p0)
        pos = pose_position if has_pose else _NO_VECTOR
        att = pose_attitude if has_pose else _NO_VECTOR
        new_state, est = estimator_step(self.state, gyro, accel, has_pose, pos, att, self.config)
        self.state = EstimatorState(*new_state)
        self.estimate = Estimate(*est)
        return self.estimate


_NO_VECTOR = np.zeros(3)
