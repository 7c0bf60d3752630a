"""EKF1 and EKF2 of section 2.4.2 (flightstack/estimation/ekf.py) against filterpy's ExtendedKalmanFilter.

The step-for-step comparison checks the filter algebra: the prediction M = A Sigma A^T + Q and the
measurement update (2.59) Sigma = M - G S G^T with its gain and (for EKF1) the yaw innovation wrapped into
[-pi, pi). filterpy is handed the same nonlinear state prediction, evaluated on filterpy's own state, and
the same A and Q; it then does its own gain and its Joseph-form covariance update. Since A and Q come from
our code on both sides, the last tests check them separately: A against a numerical Jacobian of the state
prediction, Q against B_w R_w B_w^T written out from (2.55) and (2.66).

Tolerances of the comparison: rtol 1e-9, atol 1e-12. Both sides do the same arithmetic up to rounding
(the Joseph form and M - G S G^T are algebraically equal for the optimal gain), and the filter is
contractive, so rounding does not grow over the run. Measured over all steps of these sequences:
max |x_ours - x_filterpy| = 1.3e-16 (EKF1), 5.3e-16 (EKF2); max |P_ours - P_filterpy| = 2.0e-18 (EKF1),
1.7e-17 (EKF2), with covariance entries up to 1e-2 and variances not below 9e-7. Elementwise, x and the
large entries of P agree to 1e-12 relative; small off-diagonal entries that are differences of large
products agree only to ~1e-8 relative, which is what atol carries: 1e-12 is 1e5 times the largest
absolute difference and still 1e-6 of the smallest variance, so a wrong gain or covariance term (which
changes x and P at the 1e-3 level or more) fails. A deliberate 0.1 % error in G S G^T fails all three.
"""

import math

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from flightstack.config import estimator_config
from flightstack.estimation.ekf import ekf1_matrices, ekf1_predict, ekf2_matrices, ekf2_predict, update_position_block
from flightstack.params import ParamRegistry
from frames.rotations import body_to_rates, rates_to_body, rot_body_to_world, skew

DEG = math.pi / 180.0
DT = 0.01
N_STEPS = 400
A_S = rot_body_to_world(0.03, -0.02, math.pi / 4)  # the sim's board mounting: turned 45 deg, slightly tilted
CFG = estimator_config(ParamRegistry())
ACC_NSD = np.array([CFG.acc_nsd_xy, CFG.acc_nsd_xy, CFG.acc_nsd_z])
RTOL, ATOL = 1e-9, 1e-12
H1 = np.hstack([np.eye(3), np.zeros((3, 3))])
H2 = np.hstack([np.zeros((3, 6)), np.eye(3)])
WORK = np.zeros(27)  # the in-place kernels' temporaries


def wrap(a):
    """Angle into [-pi, pi) (the positioning system's yaw convention, sim/sensors.py)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def yaw_residual(z, hx):
    y = z - hx
    y[2, 0] = wrap(y[2, 0])
    return y


class FilterpyEKF1(ExtendedKalmanFilter):
    """filterpy's EKF whose state prediction is EKF1's f, evaluated on filterpy's own state."""

    def __init__(self, x0, p0):
        super().__init__(dim_x=6, dim_z=3)
        self.x = x0.reshape(6, 1).copy()
        self.P = p0.copy()

    def predict_x(self, u=0):
        self.x = ekf1_matrices(self.x.ravel(), u, A_S, DT, CFG.gyro_nsd, CFG.gyro_bias_nsd)[0].reshape(6, 1)


class FilterpyEKF2(ExtendedKalmanFilter):
    """filterpy's EKF whose state prediction is EKF2's f; u = (a_t, omega, R_t)."""

    def __init__(self, x0, p0):
        super().__init__(dim_x=9, dim_z=3)
        self.x = x0.reshape(9, 1).copy()
        self.P = p0.copy()

    def predict_x(self, u=0):
        accel_t, omega, rot = u
        self.x = ekf2_matrices(self.x.ravel(), accel_t, omega, rot, A_S, DT, ACC_NSD, CFG.acc_bias_nsd,
                               CFG.vel_nsd)[0].reshape(9, 1)


def attitude_sequence(psi0, yaw_rate):
    """A slowly varying attitude eta(t) (rad) and its rate (rad/s) on the 100 Hz grid."""
    t = np.arange(N_STEPS) * DT
    eta = np.stack([0.2 * np.sin(0.7 * t), 0.15 * np.sin(0.5 * t + 1.0),
                    psi0 + yaw_rate * t + 0.05 * np.sin(1.3 * t)], axis=1)
    eta_dot = np.stack([0.14 * np.cos(0.7 * t), 0.075 * np.cos(0.5 * t + 1.0),
                        yaw_rate + 0.065 * np.cos(1.3 * t)], axis=1)
    return eta, eta_dot


def ekf1_data(psi0, yaw_rate, seed):
    """Gyro samples in K_s (bias + Table 2.7 noise) and wrapped attitude measurements."""
    rng = np.random.default_rng(seed)
    eta, eta_dot = attitude_sequence(psi0, yaw_rate)
    bias = np.array([0.4, -0.4, 0.4]) * DEG
    omega = np.array([rates_to_body(e[0], e[1]) @ ed for e, ed in zip(eta, eta_dot)])
    gyro = omega @ A_S + bias + CFG.gyro_nsd * rng.standard_normal((N_STEPS, 3))  # rows A_s^T omega
    meas = eta + CFG.att_msd * rng.standard_normal((N_STEPS, 3))
    meas[:, 2] = wrap(meas[:, 2])
    return eta, gyro, meas


def run_ekf1_against_filterpy(psi0, yaw_rate, seed):
    """Runs both filters, asserting equality after every step; returns our final state and the true eta."""
    eta, gyro, meas = ekf1_data(psi0, yaw_rate, seed)
    x = np.concatenate([meas[0], np.zeros(3)])
    p = np.diag([(5.0 * DEG) ** 2] * 3 + [(1.0 * DEG) ** 2] * 3)
    fp = FilterpyEKF1(x, p)
    var = CFG.att_msd ** 2
    for k in range(1, N_STEPS):
        ekf1_predict(x, p, gyro[k - 1], A_S, DT, CFG.gyro_nsd, CFG.gyro_bias_nsd, WORK)
        _, fp.F, fp.Q = ekf1_matrices(fp.x.ravel(), gyro[k - 1], A_S, DT, CFG.gyro_nsd, CFG.gyro_bias_nsd)
        fp.predict(u=gyro[k - 1])
        if k % 2 == 0:  # 50 Hz positioning against the 100 Hz loop
            update_position_block(x, p, meas[k], 0, np.full(3, var), True, np.empty(3), WORK)
            fp.update(meas[k].reshape(3, 1), HJacobian=lambda s: H1, Hx=lambda s: H1 @ s, R=var * np.eye(3),
                      residual=yaw_residual)
        np.testing.assert_allclose(x, fp.x.ravel(), rtol=RTOL, atol=ATOL, err_msg=f"x at step {k}")
        np.testing.assert_allclose(p, fp.P, rtol=RTOL, atol=ATOL, err_msg=f"P at step {k}")
    return x, eta[-1]


def test_ekf1_equals_filterpy_step_for_step():
    """EKF1 (x and P) equals filterpy's EKF after each of 400 steps (rtol 1e-9, atol 1e-12, see module
    docstring), yaw well inside (-pi, pi): prediction with A, Q and the update (2.59) agree."""
    x, eta_end = run_ekf1_against_filterpy(psi0=0.3, yaw_rate=0.1, seed=1)
    # the run is a real filtering run, not a trivial one: the attitude is tracked (3 sigma of 2/3 deg = 2 deg)
    assert np.all(np.abs(x[0:3] - eta_end) < 2.0 * DEG)


def test_ekf1_equals_filterpy_with_yaw_crossing_pi():
    """True yaw runs from pi - 0.5 to pi + 1.1 rad; measurements are wrapped into [-pi, pi) as the sim gives
    them, our estimate stays continuous. Each innovation after the crossing is off by 2 pi unless wrapped:
    our wrap must equal filterpy's with a wrapping residual, x and P to rtol 1e-9, atol 1e-12, every step."""
    x, eta_end = run_ekf1_against_filterpy(psi0=math.pi - 0.5, yaw_rate=0.4, seed=2)
    assert eta_end[2] > math.pi + 1.0  # the crossing did happen
    assert abs(x[2] - eta_end[2]) < 2.0 * DEG  # continuous yaw estimate past pi, not wrapped back


def test_yaw_innovation_wraps_into_minus_pi_pi():
    """update_position_block's yaw innovation for an estimate at 3 pi - 0.01 (continuous, one and a half turns)
    and a measurement -pi + 0.01 is +0.02 rad (to 1e-12), in [-pi, pi); roll and pitch are not wrapped."""
    x = np.array([0.1, -0.1, 3.0 * math.pi - 0.01, 0.0, 0.0, 0.0])
    p = np.eye(6) * 1e-4
    y = np.array([0.1 + 4.0, -0.1, -math.pi + 0.01])
    innovation = np.empty(3)
    update_position_block(x.copy(), p.copy(), y, 0, np.full(3, 1e-4), True, innovation, WORK)
    np.testing.assert_allclose(innovation, [4.0, 0.0, 0.02], atol=1e-12)
    y = np.array([0.1, -0.1, 3.0 * math.pi - 0.01 - 3.0])  # a negative innovation inside (-pi, pi) stays
    update_position_block(x.copy(), p.copy(), y, 0, np.full(3, 1e-4), True, innovation, WORK)
    np.testing.assert_allclose(innovation, [0.0, 0.0, -3.0], atol=1e-12)


def ekf2_data(seed):
    """A flown trajectory: position xi(t), attitude eta(t); omega = R_r eta_dot, R_t, a_t of (2.64) as the
    model expects it (body acceleration + A_s b + Table 2.7 noise), positions with 2/3 cm noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(N_STEPS) * DT
    eta, eta_dot = attitude_sequence(0.4, 0.3)
    xi = np.stack([0.5 * np.sin(0.8 * t), 0.3 * np.cos(0.6 * t), 1.0 + 0.1 * np.sin(t)], axis=1)
    xi_dot = np.stack([0.4 * np.cos(0.8 * t), -0.18 * np.sin(0.6 * t), 0.1 * np.cos(t)], axis=1)
    xi_ddot = np.stack([-0.32 * np.sin(0.8 * t), -0.108 * np.cos(0.6 * t), -0.1 * np.sin(t)], axis=1)
    bias = np.array([0.03, -0.03, 0.03])
    rot = np.array([rot_body_to_world(*e) for e in eta])
    omega = np.array([rates_to_body(e[0], e[1]) @ ed for e, ed in zip(eta, eta_dot)])
    v = np.einsum("kji,kj->ki", rot, xi_dot)  # R_t^T xi_dot
    # v_dot = R_t^T xi_ddot - omega x v; a_t = v_dot + omega x v + A_s b + A_s w1 = R_t^T xi_ddot + A_s (b + w1)
    accel_t = np.einsum("kji,kj->ki", rot, xi_ddot) + (bias + ACC_NSD * rng.standard_normal((N_STEPS, 3))) @ A_S.T
    meas = xi + CFG.pos_msd * rng.standard_normal((N_STEPS, 3))
    return xi, v, accel_t, omega, rot, meas


def test_ekf2_equals_filterpy_step_for_step():
    """EKF2 (x and P, 9 states) equals filterpy's EKF after each of 400 steps, with omega, R_t and a_t from a
    moving, rotating vehicle and A_s = R_t(0.03, -0.02, pi/4); positions at 50 Hz. rtol 1e-9, atol 1e-12
    (module docstring; measured max differences 5e-16 in x, 2e-17 in P)."""
    xi, v, accel_t, omega, rot, meas = ekf2_data(seed=3)
    x = np.concatenate([np.zeros(6), meas[0]])
    p = np.diag([0.1 ** 2] * 3 + [0.1 ** 2] * 3 + [0.05 ** 2] * 3)
    fp = FilterpyEKF2(x, p)
    var = CFG.pos_msd ** 2
    for k in range(1, N_STEPS):
        u = (accel_t[k - 1], omega[k - 1], rot[k - 1])
        ekf2_predict(x, p, *u, A_S, DT, ACC_NSD, CFG.acc_bias_nsd, CFG.vel_nsd, WORK)
        _, fp.F, fp.Q = ekf2_matrices(fp.x.ravel(), *u, A_S, DT, ACC_NSD, CFG.acc_bias_nsd, CFG.vel_nsd)
        fp.predict(u=u)
        if k % 2 == 0:
            update_position_block(x, p, meas[k], 6, np.full(3, var), False, np.empty(3), WORK)
            fp.update(meas[k].reshape(3, 1), HJacobian=lambda s: H2, Hx=lambda s: H2 @ s, R=var * np.eye(3))
        np.testing.assert_allclose(x, fp.x.ravel(), rtol=RTOL, atol=ATOL, err_msg=f"x at step {k}")
        np.testing.assert_allclose(p, fp.P, rtol=RTOL, atol=ATOL, err_msg=f"P at step {k}")
    # a real filtering run: position within 3 cm, body velocity within 0.15 m/s after 4 s (started at v = 0)
    assert np.all(np.abs(x[6:9] - xi[-1]) < 0.03)
    assert np.all(np.abs(x[0:3] - v[-1]) < 0.15)


ATTITUDES = [(0.2, -0.3, 1.0), (-0.5, 0.6, -2.5), (0.05, 1.2, 3.0)]


@pytest.mark.parametrize("eta", ATTITUDES)
def test_ekf1_jacobian_is_derivative_of_prediction(eta):
    """A of EKF1 equals the central-difference Jacobian of x_bar(x) (h = 1e-6; truncation O(h^2 |f'''|)
    ~ 1e-14 and rounding ~ 1e-16 / h ~ 1e-10, so atol 1e-8), including pitch 1.2 rad where tan is steep."""
    rng = np.random.default_rng(11)
    x = np.concatenate([eta, rng.normal(0.0, 0.02, 3)])
    gyro = rng.normal(0.0, 1.0, 3)
    _, a, _ = ekf1_matrices(x, gyro, A_S, DT, CFG.gyro_nsd, CFG.gyro_bias_nsd)
    h = 1e-6
    num = np.empty((6, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        num[:, j] = (ekf1_matrices(x + e, gyro, A_S, DT, 0.0, 0.0)[0]
                     - ekf1_matrices(x - e, gyro, A_S, DT, 0.0, 0.0)[0]) / (2 * h)
    np.testing.assert_allclose(a, num, atol=1e-8)
    assert np.abs(a[0:3, 0:2] - np.eye(3)[:, 0:2]).max() > 1e-3  # the attitude block is not trivial here


@pytest.mark.parametrize("eta", ATTITUDES)
def test_ekf1_noise_covariance_is_bw_rw_bwt(eta):
    """Q of EKF1 equals B_w R_w B_w^T with B_w = Ts diag(R_r^-1 A_s, I) (w1 enters as the gyro noise,
    (2.55)), R_w = diag(gyro_nsd^2 I, bias_nsd^2 I) (to rtol 1e-12 and atol 1e-12 max|Q|: same
    quantities in another association, so entries that should be 0 may carry rounding of 1e-16 max|Q|)."""
    x = np.concatenate([eta, np.zeros(3)])
    _, _, q = ekf1_matrices(x, np.zeros(3), A_S, DT, CFG.gyro_nsd, CFG.gyro_bias_nsd)
    bw = np.zeros((6, 6))
    bw[0:3, 0:3] = DT * body_to_rates(eta[0], eta[1]) @ A_S
    bw[3:6, 3:6] = DT * np.eye(3)
    rw = np.diag([CFG.gyro_nsd ** 2] * 3 + [CFG.gyro_bias_nsd ** 2] * 3)
    q_ref = bw @ rw @ bw.T
    np.testing.assert_allclose(q, q_ref, rtol=1e-12, atol=1e-12 * np.abs(q_ref).max())


def test_ekf2_is_the_linear_model_with_its_jacobian():
    """EKF2's prediction is linear in x: x_bar(x) = A x + Ts (a_t, 0, 0) to 1e-12, with
    A = [[I - Ts [omega x], -Ts A_s, 0], [0, I, 0], [Ts R_t, 0, I]] of (2.66)-(2.68); and
    Q = B_w R_w B_w^T, B_w = Ts diag(A_s, I, I), R_w = diag(acc_nsd^2 per sensor axis, bias^2, vel^2) (to
    rtol 1e-12, atol 1e-12 max|Q|)."""
    rng = np.random.default_rng(5)
    x = rng.normal(0.0, 1.0, 9)
    accel_t, omega = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 1.0, 3)
    rot = rot_body_to_world(0.3, -0.2, 2.0)
    x_bar, a, q = ekf2_matrices(x, accel_t, omega, rot, A_S, DT, ACC_NSD, CFG.acc_bias_nsd, CFG.vel_nsd)
    a_ref = np.eye(9)
    a_ref[0:3, 0:3] -= DT * skew(omega)
    a_ref[0:3, 3:6] = -DT * A_S
    a_ref[6:9, 0:3] = DT * rot
    np.testing.assert_allclose(a, a_ref, atol=1e-15)
    np.testing.assert_allclose(x_bar, a_ref @ x + DT * np.concatenate([accel_t, np.zeros(6)]), atol=1e-12)
    bw = DT * np.eye(9)
    bw[0:3, 0:3] = DT * A_S
    rw = np.diag(np.concatenate([ACC_NSD ** 2, [CFG.acc_bias_nsd ** 2] * 3, [CFG.vel_nsd ** 2] * 3]))
    q_ref = bw @ rw @ bw.T
    np.testing.assert_allclose(q, q_ref, rtol=1e-12, atol=1e-12 * np.abs(q_ref).max())
