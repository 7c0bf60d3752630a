"""Newton-Euler rigid body (2.6)-(2.11) with BLDC rotors (2.15), ground contact and an RK4 integrator.

State vector (17 floats, world frame K_E with z up, body frame K_h):
    0:3   position xi (m)            3:6   velocity d(xi)/dt in K_E (m/s)
    6:10  attitude quaternion (w, x, y, z), body to world
    10:13 body angular velocity omega (rad/s)
    13:17 rotor speeds Omega_1..4 (rad/s, magnitudes; spin directions in vehicle_model.ROTOR_SPIN)

The attitude is integrated as a quaternion (no gimbal lock); the equations are those of (2.11) written
for omega = R_r eta_dot, which tests/sim/test_dynamics.py checks against (2.11) in RPY form.

One deliberate difference from (2.10): the thesis writes T_gy = -omega x (I_r Omega_r) with
Omega_r = O2 + O4 - O1 - O3, but the rotors whose drag gives tau_z of (2.8) spin so that their angular
momentum is h_r = I_r (O1 + O3 - O2 - O4) e_z = -I_r Omega_r e_z. Physics is -omega x h_r, the opposite
sign; we follow physics. The reaction of accelerating rotors, -dh_r/dt, is included as well (it is
what makes a real quadrotor yaw briefly when its rotors change speed); QuadrotorParams.rotor_reaction = 0
removes it to reproduce (2.11) exactly.
"""

import math

import numpy as np
from numba import njit

from frames.rotations import cross, rot_from_quat
from sim.vehicle_model import GRAVITY, QuadrotorParams

STATE_SIZE = 17
POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
OMEGA = slice(10, 13)
ROTORS = slice(13, 17)


@njit(cache=True)
def rotor_acceleration(omega_rotor, volts, p):
    """dOmega_k/dt of (2.15) for each rotor; static friction holds a stopped rotor."""
    out = np.empty(4)
    for k in range(4):
        w = omega_rotor[k]
        d = -p.k_omega0 - p.k_omega1 * w - p.k_omega2 * w * w + p.k_u * volts[k]
        if w <= 0.0 and d < 0.0:
            d = 0.0
        out[k] = d
    return out


@njit(cache=True)
def body_wrench(omega_rotor, p):
    """Lift f (N, along body z) and torque T = (tau_x, tau_y, tau_z) (N m) of (2.8)."""
    o1 = omega_rotor[0] * omega_rotor[0]
    o2 = omega_rotor[1] * omega_rotor[1]
    o3 = omega_rotor[2] * omega_rotor[2]
    o4 = omega_rotor[3] * omega_rotor[3]
    lb = p.arm * p.lift
    tau = np.empty(3)
    tau[0] = lb * (o4 - o2)
    tau[1] = lb * (o3 - o1)
    tau[2] = p.drag_torque * (o2 + o4 - o1 - o3)
    return p.lift * (o1 + o2 + o3 + o4), tau


@njit(cache=True)
def derivative(x, volts, p, resting):
    """dx/dt for state x under motor voltages volts (V). resting: held by the floor (no body motion)."""
    dx = np.zeros(STATE_SIZE)
    rotors = x[13:17]
    rotor_acc = rotor_acceleration(rotors, volts, p)
    dx[13:17] = rotor_acc
    if resting:
        return dx
    r = rot_from_quat(x[6:10])
    vel = x[3:6]
    omega = x[10:13]
    lift, tau = body_wrench(rotors, p)

    # translation, (2.11) first line solved for xi_ddot: m xi_dd = R_t F - R_t K_t R_t^T xi_d - m G
    v_body = r.T @ vel
    force_body = np.empty(3)
    force_body[0] = -p.kt_x * v_body[0]
    force_body[1] = -p.kt_y * v_body[1]
    force_body[2] = lift - p.kt_z * v_body[2]
    acc = (r @ force_body) / p.mass
    acc[2] -= GRAVITY
    dx[0:3] = vel
    dx[3:6] = acc

    # rotation: I_h omega_dot = T - K_r omega - omega x (I_h omega + h_r) - dh_r/dt
    h_rotor = p.rotor_inertia * (rotors[0] - rotors[1] + rotors[2] - rotors[3])
    h_rotor_dot = p.rotor_inertia * (rotor_acc[0] - rotor_acc[1] + rotor_acc[2] - rotor_acc[3])
    ang_mom = np.empty(3)
    ang_mom[0] = p.ixx * omega[0]
    ang_mom[1] = p.iyy * omega[1]
    ang_mom[2] = p.izz * omega[2] + h_rotor
    gyro = cross(omega, ang_mom)
    dx[10] = (tau[0] - p.kr_x * omega[0] - gyro[0]) / p.ixx
    dx[11] = (tau[1] - p.kr_y * omega[1] - gyro[1]) / p.iyy
    dx[12] = (tau[2] - p.kr_z * omega[2] - gyro[2] - p.rotor_reaction * h_rotor_dot) / p.izz

    # attitude kinematics
    q = x[6:10]
    w, qx, qy, qz = q[0], q[1], q[2], q[3]
    a, b, c = omega[0], omega[1], omega[2]
    dx[6] = 0.5 * (-qx * a - qy * b - qz * c)
    dx[7] = 0.5 * (w * a + qy * c - qz * b)
    dx[8] = 0.5 * (w * b - qx * c + qz * a)
    dx[9] = 0.5 * (w * c + qx * b - qy * a)
    return dx


@njit(cache=True)
def is_resting(x, p):
    """True when the vehicle stands on the floor and its lift does not exceed its weight."""
    if x[2] > p.rest_height + 1e-9:
        return False
    r = rot_from_quat(x[6:10])
    lift, _ = body_wrench(x[13:17], p)
    return r[2, 2] * lift <= p.mass * GRAVITY


@njit(cache=True)
def _touch_down(x, p):
    """Perfectly inelastic floor contact: the vehicle stops, levels on its gear and keeps its yaw."""
    x[2] = p.rest_height
    x[3:6] = 0.0
    x[10:13] = 0.0
    q = x[6:10]
    psi = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
    x[6] = math.cos(0.5 * psi)
    x[7] = 0.0
    x[8] = 0.0
    x[9] = math.sin(0.5 * psi)


@njit(cache=True)
def step(x, volts, p, dt, substeps):
    """Advance state x by dt seconds with volts held (zero-order hold), in `substeps` RK4 steps.

    Voltages are saturated to [0, battery_volts]. Returns the new state (x is not modified).
    """
    u = np.empty(4)
    for k in range(4):
        u[k] = min(max(volts[k], 0.0), p.battery_volts)
    h = dt / substeps
    x = x.copy()
    for _ in range(substeps):
        resting = is_resting(x, p)
        k1 = derivative(x, u, p, resting)
        k2 = derivative(x + 0.5 * h * k1, u, p, resting)
        k3 = derivative(x + 0.5 * h * k2, u, p, resting)
        k4 = derivative(x + h * k3, u, p, resting)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        norm = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
        x[6:10] /= norm
        for k in range(4):
            if x[13 + k] < 0.0:
                x[13 + k] = 0.0
        if x[2] < p.rest_height:
            _touch_down(x, p)
    return x


def initial_state(p: QuadrotorParams, position=(0.0, 0.0, None), yaw: float = 0.0) -> np.ndarray:
    """A vehicle at rest, motors stopped; z defaults to standing on the floor."""
    x = np.zeros(STATE_SIZE)
    x[0], x[1] = position[0], position[1]
    x[2] = p.rest_height if position[2] is None else position[2]
    x[6] = math.cos(0.5 * yaw)
    x[9] = math.sin(0.5 * yaw)
    return x


def as_params(p: QuadrotorParams) -> QuadrotorParams:
    """Coerce every field to float so numba compiles one specialisation."""
    return QuadrotorParams(*(float(v) for v in p))
