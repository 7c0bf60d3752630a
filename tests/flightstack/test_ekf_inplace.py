"""The EKFs' in-place kernels (flightstack/estimation/ekf.py) against the dense formulas they are written from, and
the covariances of a flown estimator: exactly symmetric and positive definite at every step.

Tolerances: the block products add the same terms as the dense A P A^T in another order (and skip its exact
zeros), the Cholesky update forms P_b S^-1 P_b^T without the inverse: differences are rounding, ~1e-16 of the
largest entry per operation, a few tens of operations deep. rtol 1e-12 with atol 1e-14 max|P| holds them with
room and fails a wrong block or a missing noise term, which change P at the 1e-6 relative level or more.
"""

import math

import numpy as np
import pytest

from flightstack.config import estimator_config
from flightstack.estimation.ekf import ekf1_matrices, ekf1_predict, ekf2_matrices, ekf2_predict, update_position_block
from flightstack.mission import Pentagon
from flightstack.params import ParamRegistry
from frames.rotations import rot_body_to_world
from quadstack.lockstep import LockstepVehicle

DT = 0.01
A_S = rot_body_to_world(0.03, -0.02, math.pi / 4)
CFG = estimator_config(ParamRegistry())
ACC_NSD = np.array([CFG.acc_nsd_xy, CFG.acc_nsd_xy, CFG.acc_nsd_z])
RTOL = 1e-12


def _spd(n: int, rng) -> np.ndarray:
    """A random symmetric positive definite covariance with correlations and variances of 1e-6 to 1e-2."""
    m = rng.normal(0.0, 1.0, (n, n))
    scale = np.diag(10.0 ** rng.uniform(-3.0, -1.0, n))
    p = scale @ (m @ m.T + 0.1 * np.eye(n)) @ scale
    return 0.5 * (p + p.T)


def _assert_close(actual, expected):
    np.testing.assert_allclose(actual, expected, rtol=RTOL, atol=1e-14 * np.abs(expected).max())


@pytest.mark.parametrize("eta", [(0.2, -0.3, 1.0), (-0.5, 0.6, -2.5), (0.05, 1.2, 3.0)])
def test_ekf1_predict_is_a_p_at_plus_q(eta):
    rng = np.random.default_rng(1)
    x = np.concatenate([eta, rng.normal(0.0, 0.02, 3)])
    p = _spd(6, rng)
    gyro = rng.normal(0.0, 1.0, 3)
    x_bar, a, q = ekf1_matrices(x, gyro, A_S, DT, CFG.gyro_nsd, CFG.gyro_bias_nsd)
    p_new = p.copy()
    ekf1_predict(x, p_new, gyro, A_S, DT, CFG.gyro_nsd, CFG.gyro_bias_nsd, np.zeros(27))
    _assert_close(x, x_bar)
    _assert_close(p_new, a @ p @ a.T + q)
    np.testing.assert_array_equal(p_new, p_new.T)


def test_ekf2_predict_is_a_p_at_plus_q():
    rng = np.random.default_rng(2)
    for _ in range(5):
        x = rng.normal(0.0, 1.0, 9)
        p = _spd(9, rng)
        accel_t, omega = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 1.0, 3)
        rot = rot_body_to_world(*rng.uniform(-1.0, 1.0, 3))
        x_bar, a, q = ekf2_matrices(x, accel_t, omega, rot, A_S, DT, ACC_NSD, CFG.acc_bias_nsd, CFG.vel_nsd)
        p_new = p.copy()
        ekf2_predict(x, p_new, accel_t, omega, rot, A_S, DT, ACC_NSD, CFG.acc_bias_nsd, CFG.vel_nsd, np.zeros(27))
        _assert_close(x, x_bar)
        _assert_close(p_new, a @ p @ a.T + q)
        np.testing.assert_array_equal(p_new, p_new.T)


@pytest.mark.parametrize("n, start", [(6, 0), (9, 6)])
def test_update_is_m_minus_g_s_gt(n, start):
    """x + G innovation and M - G S G^T with G = M C^T S^-1, S = C M C^T + R, for C picking the block."""
    rng = np.random.default_rng(3)
    x, p = rng.normal(0.0, 1.0, n), _spd(n, rng)
    y = x[start:start + 3] + rng.normal(0.0, 0.05, 3)
    var = 10.0 ** rng.uniform(-5.0, -3.0, 3)
    s = p[start:start + 3, start:start + 3] + np.diag(var)
    gain = p[:, start:start + 3] @ np.linalg.inv(s)
    innovation_expected = y - x[start:start + 3]
    x_expected, p_expected = x + gain @ innovation_expected, p - gain @ s @ gain.T
    innovation = np.empty(3)
    update_position_block(x, p, y, start, var, False, innovation, np.zeros(27))
    np.testing.assert_array_equal(innovation, innovation_expected)
    _assert_close(x, x_expected)
    _assert_close(p, p_expected)
    np.testing.assert_array_equal(p, p.T)


def test_a_flown_estimators_covariances_stay_symmetric_positive_definite():
    """Every step of 40 s of the pentagon (take-off, turns, poses at 50 Hz): P1 (6x6) and P2 (9x9) exactly
    symmetric, their Cholesky factorisations exist and their smallest eigenvalue is positive."""
    v = LockstepVehicle(np.random.SeedSequence(7))
    smallest = np.inf
    for k in range(4000):
        if k == 200:
            v.stack.start_mission(Pentagon().items((0.0, 0.0), 1.0))
        v.step()
        state = v.stack.estimator.state
        if state is None:
            continue
        for p in (state.p1, state.p2):
            np.testing.assert_array_equal(p, p.T, err_msg=f"step {k}")
            np.linalg.cholesky(p)
            smallest = min(smallest, np.linalg.eigvalsh(p).min())
    assert smallest > 0.0
    assert v.stack.navigator.reached > 0  # it flew
