"""The rigid-body model is (2.11) with physically consistent rotor terms; the rotors follow (2.15)."""

import math

import numpy as np
import pytest

from frames.rotations import quat_from_euler, rates_to_body, rates_to_body_dot, rot_body_to_world, rot_from_quat
from sim import dynamics
from sim.vehicle_model import GRAVITY, QuadrotorParams, hover_rotor_speed, steady_rotor_voltage

P = dynamics.as_params(QuadrotorParams(rotor_reaction=0.0))
rng = np.random.default_rng(11)


def _state(eta, eta_dot, xi_dot, rotors, xi=(0.0, 0.0, 2.0)):
    x = np.zeros(dynamics.STATE_SIZE)
    x[0:3] = xi
    x[3:6] = xi_dot
    x[6:10] = quat_from_euler(*eta)
    x[10:13] = rates_to_body(eta[0], eta[1]) @ np.asarray(eta_dot)
    x[13:17] = rotors
    return x


def test_model_satisfies_2_11_in_rpy_form():
    """At random states, the sim's accelerations satisfy both lines of (2.11) to 1e-9 N / N m, with the
    gyroscopic term written with the rotors' physical angular momentum h_r = I_r (O1 - O2 + O3 - O4)."""
    kt = np.diag([P.kt_x, P.kt_y, P.kt_z])
    kr = np.diag([P.kr_x, P.kr_y, P.kr_z])
    ih = np.diag([P.ixx, P.iyy, P.izz])
    for _ in range(100):
        eta = rng.uniform([-0.6, -0.6, -math.pi], [0.6, 0.6, math.pi])
        eta_dot = rng.normal(scale=1.0, size=3)
        xi_dot = rng.normal(scale=2.0, size=3)
        rotors = rng.uniform(200, 420, size=4)
        x = _state(eta, eta_dot, xi_dot, rotors)
        volts = np.array([steady_rotor_voltage(P, w) for w in rotors])
        dx = dynamics.derivative(x, volts, P, False)
        np.testing.assert_allclose(dx[13:17], 0.0, atol=1e-9)  # steady voltages hold the rotors
        xi_dd = dx[3:6]
        rt = rot_body_to_world(*eta)
        rr = rates_to_body(eta[0], eta[1])
        rr_dot = rates_to_body_dot(eta[0], eta[1], eta_dot[0], eta_dot[1])
        eta_dd = np.linalg.solve(rr, dx[10:13] - rr_dot @ eta_dot)  # (2.5)
        o2 = rotors**2
        lift = P.lift * o2.sum()
        torque = np.array([P.arm * P.lift * (o2[3] - o2[1]), P.arm * P.lift * (o2[2] - o2[0]),
                           P.drag_torque * (o2[1] + o2[3] - o2[0] - o2[2])])
        lhs_f = P.mass * rt.T @ xi_dd + kt @ rt.T @ xi_dot + P.mass * rt.T @ np.array([0, 0, GRAVITY])
        np.testing.assert_allclose(lhs_f, [0.0, 0.0, lift], atol=1e-9)
        omega = rr @ eta_dot
        h_r = np.array([0.0, 0.0, P.rotor_inertia * (rotors[0] - rotors[1] + rotors[2] - rotors[3])])
        lhs_t = ih @ rr @ eta_dd + ih @ rr_dot @ eta_dot + kr @ omega + np.cross(omega, ih @ omega + h_r)
        np.testing.assert_allclose(lhs_t, torque, atol=1e-9)


def test_angular_momentum_is_conserved_with_spinning_rotors():
    """With no external torque (no lift, drag or aerodynamic damping) the total angular momentum of body
    and rotors, R_t (I_h omega + h_r e_z), is constant in K_E while the body tumbles. This fails with
    the sign of (2.10) as printed, which is why the model uses -omega x h_r."""
    p = dynamics.as_params(QuadrotorParams(lift=0.0, drag_torque=0.0, kr_x=0.0, kr_y=0.0, kr_z=0.0,
                                           kt_x=0.0, kt_y=0.0, kt_z=0.0))
    rotors = np.array([400.0, 150.0, 400.0, 150.0])
    x = _state((0.1, -0.2, 0.3), (0.0, 0.0, 0.0), (0, 0, 0), rotors, xi=(0, 0, 100.0))
    x[10:13] = [1.5, -0.8, 0.4]
    volts = np.array([steady_rotor_voltage(p, w) for w in rotors])
    ih = np.diag([p.ixx, p.iyy, p.izz])

    def momentum(s):
        r = rot_from_quat(s[6:10])
        h_r = p.rotor_inertia * (s[13] - s[14] + s[15] - s[16])
        return r @ (ih @ s[10:13] + np.array([0.0, 0.0, h_r]))

    l0 = momentum(x)
    for _ in range(200):  # 2 s
        x = dynamics.step(x, volts, p, 0.01, 5)
    assert np.linalg.norm(momentum(x) - l0) < 1e-8 * np.linalg.norm(l0)
    assert np.linalg.norm(x[10:13] - [1.5, -0.8, 0.4]) > 0.1  # it did tumble (gyroscopic coupling acts)


def test_yaw_reaction_of_accelerating_rotors():
    """Speeding up the counter-clockwise rotors 1 and 3 pushes the body clockwise: d(omega_z)/dt =
    -I_r * 2 dOmega/dt / I_z while the drag torques are balanced."""
    p = dynamics.as_params(QuadrotorParams())
    x = _state((0, 0, 0), (0, 0, 0), (0, 0, 0), np.full(4, 335.0))
    volts = np.full(4, steady_rotor_voltage(p, 335.0))
    volts[[0, 2]] += 1.0
    dx = dynamics.derivative(x, volts, p, False)
    expected = -p.rotor_inertia * (dx[13] + dx[15]) / p.izz
    assert dx[13] == pytest.approx(p.k_u * 1.0)
    assert dx[12] == pytest.approx(expected, rel=1e-12)


def test_rotor_follows_2_15_and_cannot_turn_backwards():
    """dOmega/dt = -k0 - k1 Omega - k2 Omega^2 + k_u u; a stopped rotor stays stopped under 0 V."""
    p = dynamics.as_params(QuadrotorParams())
    x = _state((0, 0, 0), (0, 0, 0), (0, 0, 0), [300.0, 0.0, 100.0, 50.0])
    volts = np.array([12.0, 0.0, 5.0, 0.0])
    dx = dynamics.derivative(x, volts, p, False)
    for k, (w, u) in enumerate(zip([300.0, 0.0, 100.0, 50.0], volts)):
        expected = -p.k_omega0 - p.k_omega1 * w - p.k_omega2 * w * w + p.k_u * u
        assert dx[13 + k] == pytest.approx(max(expected, 0.0) if w == 0.0 else expected)
    for _ in range(100):
        x = dynamics.step(x, volts, p, 0.01, 5)
    assert x[14] == 0.0 and x[16] >= 0.0


def test_voltage_saturates_at_the_battery():
    """Commands above the battery voltage act as the battery voltage (16.8 V)."""
    p = dynamics.as_params(QuadrotorParams())
    x = _state((0, 0, 0), (0, 0, 0), (0, 0, 0), np.full(4, 300.0))
    a = dynamics.step(x, np.full(4, 100.0), p, 0.01, 5)
    b = dynamics.step(x, np.full(4, p.battery_volts), p, 0.01, 5)
    np.testing.assert_array_equal(a, b)


def test_hover_point_is_consistent_with_the_motor_constants():
    """With the corrected b = 3.05e-5 N s^2 the vehicle hovers at 335 rad/s and 11.98 V: inside the
    battery's range, as a real vehicle must. Table 2.6's b = 3.05e-1 as extracted would hover at
    3.4 rad/s on 0.75 V, below the rotor's friction threshold k0 / k_u = 0.68 V plus back EMF."""
    p = QuadrotorParams()
    omega = hover_rotor_speed(p)
    assert omega == pytest.approx(335.5, abs=0.5)
    assert steady_rotor_voltage(p, omega) == pytest.approx(11.98, abs=0.02)
    wrong = QuadrotorParams(lift=3.05e-1)
    assert hover_rotor_speed(wrong) < 4.0
    # and at the hover point the vehicle neither climbs nor sinks
    pp = dynamics.as_params(p)
    x = _state((0, 0, 0), (0, 0, 0), (0, 0, 0), np.full(4, omega))
    dx = dynamics.derivative(x, np.full(4, steady_rotor_voltage(p, omega)), pp, False)
    np.testing.assert_allclose(dx[3:6], 0.0, atol=1e-9)
    np.testing.assert_allclose(dx[10:17], 0.0, atol=1e-9)
