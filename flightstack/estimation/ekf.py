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

The filters run in place (`ekf1_predict`, `ekf2_predict`, `update_position_block`): the products with the
Jacobians are written by their 3x3 blocks, P is kept exactly symmetric, and nothing is allocated (the fleet steps
thousands of vehicles). `ekf1_matrices` and `ekf2_matrices` give x_bar, A and Q whole: the definitions the
in-place kernels are tested against.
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
    """(x_bar, A, Q) of the prediction (2.58) for EKF1: Q = B_w R_w B_w^T (ekf1_predict's definition)."""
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
def _rows_mix(p, dst, m1, src1, m2, src2):
    """Rows dst:dst+3 of p <- m1 p[src1:src1+3] + m2 p[src2:src2+3] (m1, m2: 3x3), in place."""
    for col in range(p.shape[1]):
        u0, u1, u2 = p[src1, col], p[src1 + 1, col], p[src1 + 2, col]
        w0, w1, w2 = p[src2, col], p[src2 + 1, col], p[src2 + 2, col]
        for i in range(3):
            p[dst + i, col] = (m1[i, 0] * u0 + m1[i, 1] * u1 + m1[i, 2] * u2
                               + m2[i, 0] * w0 + m2[i, 1] * w1 + m2[i, 2] * w2)


@njit(cache=True)
def _cols_mix(p, dst, m1, src1, m2, src2):
    """Columns dst:dst+3 of p <- p[:, src1:src1+3] m1^T + p[:, src2:src2+3] m2^T, in place."""
    for row in range(p.shape[0]):
        u0, u1, u2 = p[row, src1], p[row, src1 + 1], p[row, src1 + 2]
        w0, w1, w2 = p[row, src2], p[row, src2 + 1], p[row, src2 + 2]
        for i in range(3):
            p[row, dst + i] = (m1[i, 0] * u0 + m1[i, 1] * u1 + m1[i, 2] * u2
                               + m2[i, 0] * w0 + m2[i, 1] * w1 + m2[i, 2] * w2)


@njit(cache=True)
def _rows_add(p, dst, m, src):
    """Rows dst:dst+3 of p += m p[src:src+3] (another block of rows), in place."""
    for col in range(p.shape[1]):
        u0, u1, u2 = p[src, col], p[src + 1, col], p[src + 2, col]
        for i in range(3):
            p[dst + i, col] += m[i, 0] * u0 + m[i, 1] * u1 + m[i, 2] * u2


@njit(cache=True)
def _cols_add(p, dst, m, src):
    """Columns dst:dst+3 of p += p[:, src:src+3] m^T (another block of columns), in place."""
    for row in range(p.shape[0]):
        u0, u1, u2 = p[row, src], p[row, src + 1], p[row, src + 2]
        for i in range(3):
            p[row, dst + i] += m[i, 0] * u0 + m[i, 1] * u1 + m[i, 2] * u2


@njit(cache=True)
def _symmetrize(p):
    """P <- (P + P^T) / 2, in place: exactly symmetric."""
    for i in range(p.shape[0]):
        for j in range(i + 1, p.shape[0]):
            mean = 0.5 * (p[i, j] + p[j, i])
            p[i, j] = mean
            p[j, i] = mean


@njit(cache=True)
def _add_block_noise(p, at, g, nsd0, nsd1, nsd2):
    """P[at:at+3, at:at+3] += g diag(nsd^2) g^T: noise of std nsd per axis entering through g (3x3)."""
    for i in range(3):
        for j in range(3):
            p[at + i, at + j] += (g[i, 0] * g[j, 0] * nsd0 * nsd0 + g[i, 1] * g[j, 1] * nsd1 * nsd1
                                  + g[i, 2] * g[j, 2] * nsd2 * nsd2)


@njit(cache=True)
def ekf1_predict(x, p, gyro, mount_rot, dt, gyro_nsd, bias_nsd, work):
    """EKF1's prediction (2.58) in place: x <- x_bar, P <- A P A^T + Q of ekf1_matrices, by blocks:
    A = [[F, G], [0, I]] with F = I + Ts d(R_r^-1 omega)/d eta, G = -Ts R_r^-1 A_s, and Q = diag(gyro_nsd^2 G G^T,
    (Ts bias_nsd)^2 I). work: at least 18 floats, overwritten."""
    phi, theta = x[0], x[1]
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    tt, tan_theta = st / ct, math.tan(theta)
    b0, b1, b2 = gyro[0] - x[3], gyro[1] - x[4], gyro[2] - x[5]
    w0 = mount_rot[0, 0] * b0 + mount_rot[0, 1] * b1 + mount_rot[0, 2] * b2  # omega = A_s (gyro - bias)
    w1 = mount_rot[1, 0] * b0 + mount_rot[1, 1] * b1 + mount_rot[1, 2] * b2
    w2 = mount_rot[2, 0] * b0 + mount_rot[2, 1] * b1 + mount_rot[2, 2] * b2
    # R_r^-1 of (2.4), as frames.rotations.body_to_rates writes it
    r01, r02, r11, r12, r21, r22 = sf * tan_theta, cf * tan_theta, cf, -sf, sf / ct, cf / ct
    x[0] += dt * (w0 + r01 * w1 + r02 * w2)
    x[1] += dt * (r11 * w1 + r12 * w2)
    x[2] += dt * (r21 * w1 + r22 * w2)
    a = sf * w1 + cf * w2
    b = cf * w1 - sf * w2
    f = work[0:9].reshape(3, 3)
    f[0, 0], f[0, 1], f[0, 2] = 1.0 + dt * b * tt, dt * a / (ct * ct), 0.0
    f[1, 0], f[1, 1], f[1, 2] = -dt * a, 1.0, 0.0
    f[2, 0], f[2, 1], f[2, 2] = dt * b / ct, dt * a * st / (ct * ct), 1.0
    g = work[9:18].reshape(3, 3)
    for j in range(3):
        m0, m1, m2 = mount_rot[0, j], mount_rot[1, j], mount_rot[2, j]
        g[0, j] = -dt * (m0 + r01 * m1 + r02 * m2)
        g[1, j] = -dt * (r11 * m1 + r12 * m2)
        g[2, j] = -dt * (r21 * m1 + r22 * m2)
    _rows_mix(p, 0, f, 0, g, 3)
    _cols_mix(p, 0, f, 0, g, 3)
    _symmetrize(p)
    _add_block_noise(p, 0, g, gyro_nsd, gyro_nsd, gyro_nsd)
    bias_var = (dt * bias_nsd) ** 2
    for i in range(3):
        p[3 + i, 3 + i] += bias_var


@njit(cache=True)
def ekf2_predict(x, p, accel_t, omega, rot, mount_rot, dt, acc_nsd, bias_nsd, vel_nsd, work):
    """EKF2's prediction in place: x <- x_bar, P <- A P A^T + Q of ekf2_matrices, by blocks:
    A = [[F, G, 0], [0, I, 0], [H, 0, I]] with F = I - Ts [omega x], G = -Ts A_s, H = Ts R_t, and
    Q = diag(G diag(acc_nsd^2) G^T, (Ts bias_nsd)^2 I, (Ts vel_nsd)^2 I). work: at least 27 floats, overwritten."""
    f, g, h = work[0:9].reshape(3, 3), work[9:18].reshape(3, 3), work[18:27].reshape(3, 3)
    f[0, 0], f[0, 1], f[0, 2] = 1.0, dt * omega[2], -dt * omega[1]
    f[1, 0], f[1, 1], f[1, 2] = -dt * omega[2], 1.0, dt * omega[0]
    f[2, 0], f[2, 1], f[2, 2] = dt * omega[1], -dt * omega[0], 1.0
    for i in range(3):
        for j in range(3):
            g[i, j] = -dt * mount_rot[i, j]
            h[i, j] = dt * rot[i, j]
    v0, v1, v2, b0, b1, b2 = x[0], x[1], x[2], x[3], x[4], x[5]
    for i in range(3):
        x[6 + i] += h[i, 0] * v0 + h[i, 1] * v1 + h[i, 2] * v2
        x[i] = (f[i, 0] * v0 + f[i, 1] * v1 + f[i, 2] * v2 + g[i, 0] * b0 + g[i, 1] * b1 + g[i, 2] * b2
                + dt * accel_t[i])
    _rows_add(p, 6, h, 0)  # the position rows first: they read the velocity rows before those change
    _rows_mix(p, 0, f, 0, g, 3)
    _cols_add(p, 6, h, 0)
    _cols_mix(p, 0, f, 0, g, 3)
    _symmetrize(p)
    _add_block_noise(p, 0, g, acc_nsd[0], acc_nsd[1], acc_nsd[2])
    bias_var, vel_var = (dt * bias_nsd) ** 2, (dt * vel_nsd) ** 2
    for i in range(3):
        p[3 + i, 3 + i] += bias_var
        p[6 + i, 6 + i] += vel_var


@njit(cache=True)
def update_position_block(x, p, y, start, meas_var, wrap_last, innovation, work):
    """Time update (2.59) in place for y = x[start:start+3] + noise of variances meas_var (3,), one per axis.

    With S = P_bb + R = L L^T (Cholesky, b the block) and W = P[:, b] L^-T: x += W L^-1 (y - x_b) and
    P -= W W^T, which is M - G S G^T for the gain G = P[:, b] S^-1; P stays exactly symmetric. The innovation
    y - x_b goes to `innovation` (3,); wrap_last: its third component wrapped into [-pi, pi) (yaw).
    work: at least 3 len(x) floats, overwritten.
    """
    for i in range(3):
        innovation[i] = y[i] - x[start + i]
    if wrap_last:
        innovation[2] = (innovation[2] + math.pi) % (2.0 * math.pi) - math.pi
    s00, s11, s22 = p[start, start] + meas_var[0], p[start + 1, start + 1] + meas_var[1], \
        p[start + 2, start + 2] + meas_var[2]
    l00 = math.sqrt(s00)
    l10, l20 = p[start + 1, start] / l00, p[start + 2, start] / l00
    l11 = math.sqrt(s11 - l10 * l10)
    l21 = (p[start + 2, start + 1] - l20 * l10) / l11
    l22 = math.sqrt(s22 - l20 * l20 - l21 * l21)
    n = x.shape[0]
    w = work[:3 * n].reshape(n, 3)
    for r in range(n):  # W = P[:, b] L^-T: each row by forward substitution
        w0 = p[r, start] / l00
        w1 = (p[r, start + 1] - l10 * w0) / l11
        w[r, 0], w[r, 1], w[r, 2] = w0, w1, (p[r, start + 2] - l20 * w0 - l21 * w1) / l22
    z0 = innovation[0] / l00
    z1 = (innovation[1] - l10 * z0) / l11
    z2 = (innovation[2] - l20 * z0 - l21 * z1) / l22
    for r in range(n):
        x[r] += w[r, 0] * z0 + w[r, 1] * z1 + w[r, 2] * z2
        for c in range(r, n):
            value = p[r, c] - (w[r, 0] * w[c, 0] + w[r, 1] * w[c, 1] + w[r, 2] * w[c, 2])
            p[r, c] = value
            p[c, r] = value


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
    """(x_bar, A, Q) of EKF2's prediction (ekf2_predict's definition); omega, rot = R_t from EKF1's estimates.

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
