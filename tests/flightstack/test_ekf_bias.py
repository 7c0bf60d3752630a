"""The full estimator of Fig. 2.2 (EKF1 -> differentiator -> a_t -> EKF2) recovers constant sensor biases.

Synthetic data, generated here with seeded numpy Generators and the sim's sensor conventions
(sim/sensors.py): gyro in K_s, omega_s = A_s^T omega + b_g + noise; the accelerometer reads specific force,
computed by sim.sensors.specific_force_at on a sim state vector (pos 0:3, vel 3:6, quaternion 6:10,
omega 10:13, rotors 13:17) so that gravity (+g up at rest) and the lever-arm terms of the off-CoG board
are exactly the sim's; pose (position, roll-pitch-yaw with yaw wrapped into [-pi, pi)) at 50 Hz against the
100 Hz IMU. Noise is Table 2.7's read as sigma = range / 3: gyro 2/3 deg/s, accelerometer (1/3, 1/3, 1/30)
m/s^2 per sensor axis, position 2/3 cm, attitude 2/3 deg. Biases: gyro (0.4, -0.4, 0.4) deg/s and
accelerometer (0.03, -0.03, 0.03) m/s^2, both in K_s. The estimator runs with the registry defaults
(flightstack.config) and starts with zero bias estimates.

Bounds, at t = 60 s after the first pose sample, per axis of K_s (measured at 60 s over 30 seeds each,
seeds 200-229, maximum | largest per-axis rms of the error; the filter's own 1-sigma in brackets):
    vehicle at rest          gyro 0.039 | 0.012 deg/s [0.017]   accel x, y 0.011 | 0.005 m/s^2 [0.0045],
                             accel z 0.0017 | 0.0007 m/s^2 [0.0010]
    yaw rate 0.2 rad/s       gyro 0.039 | 0.013 deg/s [0.017]   accel x, y 0.011 | 0.005, z 0.0017 | 0.0007
    yaw rate 2 rad/s         gyro 0.054 | 0.025 deg/s [0.031 in x, y]   accel x, y 0.011 | 0.005, z 0.0018
The tests assert gyro < 0.08 deg/s (0.1 deg/s at 2 rad/s), accel x, y < 0.02 m/s^2, accel z < 0.004 m/s^2:
about 2x the worst of the 30 seeds, a fifth (gyro) to two thirds (accel x, y) of the biases themselves, so
an estimator that leaves a bias at zero, gets its sign wrong, or keeps it in the wrong frame (A_s^T for A_s
turns the x, y components of the 45 deg turned board by 90 deg) fails; so does one that drops the
lever-arm terms (the 2 rad/s case).
"""

import math

import numpy as np

from flightstack.config import estimator_config, estimator_initial_std, imu_mounting
from flightstack.estimation.estimator import StateEstimator
from flightstack.params import ParamRegistry
from frames.rotations import euler_from_quat, quat_from_euler, rates_to_body
from sim.sensors import specific_force_at

DEG = math.pi / 180.0
DT = 0.01
GYRO_BIAS = np.array([0.4, -0.4, 0.4]) * DEG  # rad/s, K_s
ACCEL_BIAS = np.array([0.03, -0.03, 0.03])  # m/s^2, K_s
GYRO_STD = 2.0 / 3.0 * DEG
ACCEL_STD = np.array([1.0, 1.0, 0.1]) / 3.0
POS_STD = 0.02 / 3.0
ATT_STD = 2.0 / 3.0 * DEG
POSITION = np.array([0.5, -0.3, 1.0])
ATTITUDE = (0.02, -0.01, 0.7)  # roll, pitch, initial yaw (rad): a slightly tilted vehicle
SECONDS = 60.0
SEEDS = (0, 1, 2, 3)


def bias_errors(seed, yaw_rate, seconds=SECONDS):
    """Runs the estimator on a vehicle with fixed CoG, fixed roll and pitch and constant yaw rate (rad/s);
    returns the gyro bias error (rad/s) and the accel bias error (m/s^2) in K_s at the end."""
    rng = np.random.default_rng(seed)
    registry = ParamRegistry()
    mount_rot, mount_pos = imu_mounting(registry)
    est = StateEstimator(estimator_config(registry), mount_rot, mount_pos, estimator_initial_std(registry))
    phi, theta, psi0 = ATTITUDE
    omega = rates_to_body(phi, theta) @ np.array([0.0, 0.0, yaw_rate])  # constant body rate
    x = np.zeros(17)
    x[0:3] = POSITION
    x[10:13] = omega
    accel_world = np.zeros(3)  # the CoG does not move
    omega_dot = np.zeros(3)  # constant body rate: no angular acceleration (but omega x (omega x p_s) remains)
    for k in range(int(round(seconds / DT))):
        q = quat_from_euler(phi, theta, psi0 + yaw_rate * k * DT)
        x[6:10] = q
        noise = rng.standard_normal(12)
        gyro = mount_rot.T @ omega + GYRO_BIAS + GYRO_STD * noise[0:3]
        accel = specific_force_at(x, accel_world, omega_dot, mount_rot, mount_pos) + ACCEL_BIAS + ACCEL_STD * noise[3:6]
        if k % 2 == 0:
            attitude = euler_from_quat(q) + ATT_STD * noise[9:12]
            attitude[2] = (attitude[2] + math.pi) % (2.0 * math.pi) - math.pi
            est.step(gyro, accel, POSITION + POS_STD * noise[6:9], attitude)
        else:
            est.step(gyro, accel)
    e = est.estimate
    return e.gyro_bias - GYRO_BIAS, e.accel_bias - ACCEL_BIAS


def check_bias_errors(yaw_rate, gyro_bound):
    for seed in SEEDS:
        gyro_err, accel_err = bias_errors(seed, yaw_rate)
        assert np.all(np.abs(gyro_err) < gyro_bound), (seed, gyro_err / DEG)
        assert np.all(np.abs(accel_err[0:2]) < 0.02), (seed, accel_err)
        assert abs(accel_err[2]) < 0.004, (seed, accel_err)


def test_biases_recovered_at_rest():
    """Vehicle at rest (slightly tilted, 4 seeds): after 60 s the gyro bias error is below 0.08 deg/s per axis,
    the accel bias error below 0.02 m/s^2 in sensor x, y and 0.004 m/s^2 in z (module docstring: 2x the worst
    of 30 seeds; the biases are 0.4 deg/s and 0.03 m/s^2)."""
    check_bias_errors(yaw_rate=0.0, gyro_bound=0.08 * DEG)


def test_biases_recovered_while_yawing():
    """Vehicle turning at a constant 0.2 rad/s (yaw passes +-pi about twice a minute, the measurement wraps):
    the same bounds as at rest hold after 60 s, 4 seeds. The board's lever arm adds omega x (omega x p_s),
    0.002 m/s^2 here, to the reading; the estimator removes it."""
    check_bias_errors(yaw_rate=0.2, gyro_bound=0.08 * DEG)


def test_biases_recovered_while_spinning_lever_arm():
    """Vehicle turning at 2 rad/s: the centripetal term omega x (omega x p_s) of the off-CoG board is 0.2 m/s^2
    in K_h, constant, so an estimator that got the lever arm wrong would book it (in K_s) as accel bias and
    miss the 0.02 m/s^2 bound ten times over. After 60 s: gyro bias error below 0.1 deg/s (worst of 30 seeds
    0.054: the horizontal gyro biases are seen from a spinning frame), accel bounds as at rest."""
    check_bias_errors(yaw_rate=2.0, gyro_bound=0.1 * DEG)


def test_bias_estimate_starts_at_zero():
    """The biases are learned, not given: 0.1 s after the start (5 pose samples) the largest gyro bias error is
    still above half the bias (0.2 deg/s; measured 0.39-0.51 over seeds 0-4) and the largest accel bias error
    above 0.015 m/s^2 (measured 0.031-0.033). Guards the tests above against a filter that would be
    initialised at the true biases."""
    gyro_err, accel_err = bias_errors(0, 0.0, seconds=0.1)
    assert np.abs(gyro_err).max() > 0.2 * DEG
    assert np.abs(accel_err).max() > 0.015
