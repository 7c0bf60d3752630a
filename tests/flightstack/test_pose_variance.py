"""External poses' own covariance in the EKFs: the estimator's per-measurement variances and EKF_EV_NOISE_MD
(the MAVLink covariance's conversion to K_E: mavlink/test_external_pose.py)."""

import numpy as np

from flightstack.config import estimator_config, estimator_initial_std, imu_mounting
from flightstack.estimation.estimator import StateEstimator
from flightstack.onboard import FlightStack
from flightstack.params import ParamRegistry

GYRO, ACCEL = np.zeros(3), np.array([0.0, 0.0, 9.81])


def _estimator() -> StateEstimator:
    registry = ParamRegistry()
    return StateEstimator(estimator_config(registry), *imu_mounting(registry), estimator_initial_std(registry))


def _fly(variance, poses: int = 1) -> np.ndarray:
    """EKF2's position after a pose at the origin, then poses 1 cm east with the given variances."""
    est = _estimator()
    est.step(GYRO, ACCEL, np.zeros(3), np.zeros(3))
    for _ in range(poses):
        est.step(GYRO, ACCEL, np.array([0.01, 0.0, 0.0]), np.zeros(3), variance)
    return est.out[4].copy()


def test_variances_equal_to_the_parameters_give_the_parameters_update():
    registry = ParamRegistry()
    own = np.array([registry["EKF2_POS_MSD"] ** 2] * 3 + [registry["EKF1_ATT_MSD"] ** 2] * 3)
    np.testing.assert_array_equal(_fly(own, 20), _fly(None, 20))
    np.testing.assert_array_equal(_fly(np.full(6, np.nan), 20), _fly(None, 20))


def test_a_larger_variance_moves_the_estimate_less_on_its_axis_only():
    registry = ParamRegistry()
    base = registry["EKF2_POS_MSD"] ** 2
    doubtful_east = np.array([100 * base, base, base] + [registry["EKF1_ATT_MSD"] ** 2] * 3)
    trusted, doubted = _fly(None), _fly(doubtful_east)
    assert 0 < doubted[0] < 0.5 * trusted[0]
    np.testing.assert_allclose(doubted[1:], trusted[1:], atol=1e-12)


def test_ev_noise_mode_0_uses_the_variances_and_1_keeps_the_parameters():
    """With EKF_EV_NOISE_MD = 1 (the default) the flight stack ignores a pose's variances; with 0 it uses them."""
    assert ParamRegistry()["EKF_EV_NOISE_MD"] == 1
    stacks = []
    for mode, variance in ((0, None), (1, np.full(6, 1.0)), (0, np.full(6, 1.0))):
        stack = FlightStack()
        stack.params.set("EKF_EV_NOISE_MD", mode)
        stack.step(GYRO, ACCEL, np.zeros(4), np.zeros(3), np.zeros(3))
        stack.step(GYRO, ACCEL, np.zeros(4), np.array([0.01, 0.0, 0.0]), np.zeros(3), variance)
        stacks.append(stack.estimator.out[4].copy())
    np.testing.assert_array_equal(stacks[0], stacks[1])
    assert stacks[2][0] < 0.1 * stacks[0][0]
