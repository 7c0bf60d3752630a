"""The two EKFs of section 2.4.2 as pure numba functions: (x, P, inputs) -> (x, P).

EKF1 (2.50)-(2.60): x = (eta, omega_s_bias), input the gyro omega_m in K_s, measurement eta_m.
    x1' = x1 + Ts R_r^-1(x1) A_s (u - x2 + w1),  x2' = x2 + Ts w2,  y = x1 + z
EKF2 (2.61)-(2.68): x = (v in K_h, accel bias in K_s, xi in K_E), input a_t of (2.64).
    x1' = (I - Ts [omega x]) x1 - Ts A_s x2 + Ts u + Ts A_s w1,  x2' = x2 + Ts w2,
    x3' = x3 + Ts R_t x1 + Ts w3,  y = x3 + Ts z
Noise enters through B_w as (2.58) writes it. The noise parameters are standard deviations in physical
units: of w1, w2, w3 as they appear in (2.55), (2.66), and of the whole measurement noise (z for EKF1,
Ts z for EKF2), so that no parameter hides a factor Ts.
The time update follows (2.59): Sigma = M - G S G^T. tests/flightstack/test_ekf_filterpy.py checks
every step against filterpy's ExtendedKalmanFilter.
"""

import math

import numpy as np
from numba import njit

from frames.rotations import body_to_rates, skew
from packing.layout import Layout

#: The filters' state vectors: EKF1's eta (rad) and gyro bias (rad/s, K_s); EKF2's v (m/s, K_h), accelerometer
#: bias (m/s^2, K_s) and xi (m, K_E). The Jacobians below are written in these blocks.
X1 = Layout([("attitude", 3), ("gyro_bias", 3)], size=6)
X2 = Layout([("velocity", 3), ("accel_bias", 3), ("position", 3)], size=9)


@njit(cache=True)
def _rates_jacobian(phi, theta, omega):
    """d(R_r^-1(phi, theta) omega)/d(phi, theta, psi), 3x3."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    tt = st / ct
    a = sf * omega[1] + cf * omega[2]
    b = cf * omega[1] - sf * omega[2]
    j = np.zeros((3, 3))
    j[0, 0] = b * tt
    j[0, 1] = a / (ct * ct)
    j[1, 0] = -a
    j[2, 0] = b / ct
    j[2, 1] = a * st / (ct * ct)
    return j


@njit(cache=True)
def ekf1_matrices(x, gyro, mount_rot, dt, gyro_nsd, bias_nsd):
    """(x_bar, A, Q) of the prediction (2.58) for EKF1: Q = B_w R_w B_w^T."""
    rinv = body_to_rates(x[0], x[1])
    omega = mount_rot @ (gyro - x[3:6])
    x_bar = x.copy()
    x_bar[0:3] = x[0:3] + dt * (rinv @ omega)
    a = np.eye(6)
    a[0:3, 0:3] += dt * _rates_jacobian(x[0], x[1], omega)
    ra = rinv @ mount_rot
    a[0:3, 3:6] = -dt * ra
    q = np.zeros((6, 6))
    q[0:3, 0:3] = (dt * gyro_nsd) ** 2 * (ra @ ra.T)
    for i in range(3):
        q[3 + i, 3 + i] = (dt * bias_nsd) ** 2
    return x_bar, a, q


@njit(cache=True)
def predict(x_bar, p, a, q):
    """M = A Sigma A^T + Q; returns (x_bar, M)."""
    return x_bar, a @ p @ a.T + q


@njit(cache=True)
def update_position_block(x, p, y, start, meas_var, wrap_last):
    """Time update (2.59) for y = x[start:start+3] + noise of variances meas_var (3,), one per axis.

    wrap_last: wrap the third innovation component into [-pi, pi) (yaw).
    """
    innovation = y - x[start:start + 3]
    if wrap_last:
        innovation[2] = (innovation[2] + math.pi) % (2.0 * math.pi) - math.pi
    s = p[start:start + 3, start:start + 3].copy()
    for i in range(3):
        s[i, i] += meas_var[i]
    pht = p[:, start:start + 3].copy()  # M C^T
    gain = pht @ np.linalg.inv(s)
    x_new = x + gain @ innovation
    p_new = p - gain @ s @ gain.T
    p_new = 0.5 * (p_new + p_new.T)
    return x_new, p_new, innovation


@njit(cache=True)
def within_gate(x, p, y, start, meas_var, wrap_last, gate, floor):
    """Whether every axis of the innovation y - x[start:start+3] is within `gate` standard deviations of its
    innovation variance P_ii + R_ii (PX4's innovation test: innovation^2 <= gate^2 (P_ii + R_ii)), or within
    `floor` (the innovation no gate rejects, in y's unit)."""
    for i in range(3):
        innovation = y[i] - x[start + i]
        if wrap_last and i == 2:
            innovation = (innovation + math.pi) % (2.0 * math.pi) - math.pi
        bound = max(gate * gate * (p[start + i, start + i] + meas_var[i]), floor * floor)
        if not innovation * innovation <= bound:
            return False
    return True


@njit(cache=True)
def ekf2_matrices(x, accel_t, omega, rot, mount_rot, dt, acc_nsd, bias_nsd, vel_nsd):
    """(x_bar, A, Q) of EKF2's prediction; omega, rot = R_t from EKF1's estimates.

    acc_nsd: accelerometer noise std per sensor axis (3,), entering as Ts A_s w1.
    """
    w = skew(omega)
    a = np.eye(9)
    a[0:3, 0:3] -= dt * w
    a[0:3, 3:6] = -dt * mount_rot
    a[6:9, 0:3] = dt * rot
    x_bar = np.empty(9)
    x_bar[0:3] = x[0:3] - dt * (w @ x[0:3]) - dt * (mount_rot @ x[3:6]) + dt * accel_t
    x_bar[3:6] = x[3:6]
    x_bar[6:9] = x[6:9] + dt * (rot @ x[0:3])
    q = np.zeros((9, 9))
    bw = dt * mount_rot
    q[0:3, 0:3] = (bw * (acc_nsd * acc_nsd)) @ bw.T
    for i in range(3):
        q[3 + i, 3 + i] = (dt * bias_nsd) ** 2
        q[6 + i, 6 + i] = (dt * vel_nsd) ** 2
    return x_bar, a, q
