"""Rotation facts of (2.1)-(2.5) across random angles."""

import math

import numpy as np
import pytest

from frames.rotations import (
    body_to_rates,
    euler_from_quat,
    eulers_from_quats,
    quat_from_euler,
    quats_from_eulers,
    rates_to_body,
    rates_to_body_dot,
    rot_body_to_world,
    rot_from_quat,
    skew,
    wrap_pi,
)

rng = np.random.default_rng(7)
ANGLES = [(rng.uniform(-math.pi, math.pi), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi)) for _ in range(200)]


@pytest.mark.parametrize("phi,theta,psi", ANGLES[:50])
def test_rt_is_a_rotation(phi, theta, psi):
    """R_t of (2.1) is orthonormal with determinant +1 (to 1e-12)."""
    r = rot_body_to_world(phi, theta, psi)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


def test_rt_is_yaw_pitch_roll_composition():
    """R_t = R_z(psi) R_y(theta) R_x(phi): body x points along the heading, z up when level."""
    for phi, theta, psi in ANGLES[:20]:
        rx = np.array([[1, 0, 0], [0, math.cos(phi), -math.sin(phi)], [0, math.sin(phi), math.cos(phi)]])
        ry = np.array([[math.cos(theta), 0, math.sin(theta)], [0, 1, 0], [-math.sin(theta), 0, math.cos(theta)]])
        rz = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
        np.testing.assert_allclose(rot_body_to_world(phi, theta, psi), rz @ ry @ rx, atol=1e-12)


def test_rr_times_its_inverse_is_identity():
    """R_r of (2.3) times R_r^-1 of (2.4) is the identity (to 1e-9, pitch within +-80 deg)."""
    for phi, theta, _ in ANGLES:
        np.testing.assert_allclose(rates_to_body(phi, theta) @ body_to_rates(phi, theta), np.eye(3), atol=1e-9)


def test_rr_maps_euler_rates_to_body_rates():
    """omega = R_r eta_dot: the body rate from differentiating R_t numerically, R_t^T dR_t/dt = [omega x]."""
    h = 1e-6
    for phi, theta, psi in ANGLES[:30]:
        eta = np.array([phi, theta, psi])
        eta_dot = rng.normal(size=3)
        r0 = rot_body_to_world(*(eta - h * eta_dot))
        r1 = rot_body_to_world(*(eta + h * eta_dot))
        w = rot_body_to_world(*eta).T @ ((r1 - r0) / (2 * h))
        omega = np.array([w[2, 1], w[0, 2], w[1, 0]])
        np.testing.assert_allclose(rates_to_body(phi, theta) @ eta_dot, omega, atol=1e-6)


def test_rr_dot_is_the_time_derivative_of_rr():
    """dR_r/dphi phi_dot + dR_r/dtheta theta_dot matches a central difference (to 1e-6)."""
    h = 1e-6
    for phi, theta, _ in ANGLES[:30]:
        pd, td = rng.normal(size=2)
        numeric = (rates_to_body(phi + h * pd, theta + h * td) - rates_to_body(phi - h * pd, theta - h * td)) / (2 * h)
        np.testing.assert_allclose(rates_to_body_dot(phi, theta, pd, td), numeric, atol=1e-6)


def test_quaternion_round_trip():
    """quat_from_euler gives the same rotation as R_t, and euler_from_quat inverts it (pitch < 90 deg)."""
    for phi, theta, psi in ANGLES[:50]:
        q = quat_from_euler(phi, theta, psi)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(rot_from_quat(q), rot_body_to_world(phi, theta, psi), atol=1e-12)
        np.testing.assert_allclose(euler_from_quat(q), [phi, theta, psi], atol=1e-9)


def test_row_wise_conversions_are_the_single_ones():
    """quats_from_eulers and eulers_from_quats apply the single conversions row by row, exactly."""
    eulers = np.array(ANGLES[:50])
    quats = quats_from_eulers(eulers)
    np.testing.assert_array_equal(quats, [quat_from_euler(*e) for e in eulers])
    np.testing.assert_array_equal(eulers_from_quats(quats), [euler_from_quat(q) for q in quats])


def test_skew_is_the_cross_product():
    a, b = rng.normal(size=3), rng.normal(size=3)
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-14)


def test_wrap_pi_range():
    for a in np.linspace(-20, 20, 401):
        w = wrap_pi(a)
        assert -math.pi <= w < math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12) and math.isclose(math.sin(w), math.sin(a), abs_tol=1e-12)
