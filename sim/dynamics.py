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
removes it to reproduce (2.11) exactly. The packed parameters end with an external disturbance, a force in K_E and
a torque in K_h (QuadrotorParams.gust_*, written by the world from sim/gusts.py; zero unless it has gusts).
"""

import math

import numpy as np
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from packing.layout import Layout
from sim.vehicle_model import GRAVITY, QuadrotorParams

#: The state vector (see above); POS ... ROTORS its slices, _*0 their first elements for scalar code.
STATE = Layout([("position", 3), ("velocity", 3), ("quaternion", 4), ("omega", 3), ("rotor_speeds", 4)], size=17)
STATE_SIZE = STATE.size
POS, VEL, QUAT, OMEGA, ROTORS = (STATE[name] for name in STATE)
_POS0, _VEL0, _QUAT0, _OMEGA0, _ROTOR0 = POS.start, VEL.start, QUAT.start, OMEGA.start, ROTORS.start
assert ROTORS.stop == STATE_SIZE  # derivative_into holds everything before the rotors still at rest


@njit(cache=True, inline="always")
def derivative_into(x, volts, p, resting, dx):
    """dx <- dx/dt for state x under motor voltages volts (V). resting: held by the floor (no body motion).

    Scalar code with no temporaries: this runs four times per RK4 substep, inlined in numba's IR (a call passes
    the parameters' tuple by value, about a fifth of step_into's time).
    """
    for k in range(4):
        w = x[_ROTOR0 + k]
        d = -p.k_omega0 - p.k_omega1 * w - p.k_omega2 * w * w + p.k_u * volts[k]
        if w <= 0.0 and d < 0.0:
            d = 0.0
        dx[_ROTOR0 + k] = d
    if resting:
        for i in range(_ROTOR0):  # all but the rotors, which come last
            dx[i] = 0.0
        return
    qw, qx, qy, qz = x[_QUAT0], x[_QUAT0 + 1], x[_QUAT0 + 2], x[_QUAT0 + 3]
    # body-to-world rotation of the quaternion
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    vx, vy, vz = x[_VEL0], x[_VEL0 + 1], x[_VEL0 + 2]
    w1, w2, w3, w4 = x[_ROTOR0], x[_ROTOR0 + 1], x[_ROTOR0 + 2], x[_ROTOR0 + 3]
    o1, o2, o3, o4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
    lift = p.lift * (o1 + o2 + o3 + o4)
    lb = p.arm * p.lift

    # translation, (2.11) first line solved for xi_ddot: m xi_dd = R_t (F - K_t R_t^T xi_d) + d_F - m G
    bx = r00 * vx + r10 * vy + r20 * vz
    by = r01 * vx + r11 * vy + r21 * vz
    bz = r02 * vx + r12 * vy + r22 * vz
    fx = -p.kt_x * bx
    fy = -p.kt_y * by
    fz = lift - p.kt_z * bz
    dx[_POS0], dx[_POS0 + 1], dx[_POS0 + 2] = vx, vy, vz
    dx[_VEL0] = (r00 * fx + r01 * fy + r02 * fz + p.gust_force_x) / p.mass
    dx[_VEL0 + 1] = (r10 * fx + r11 * fy + r12 * fz + p.gust_force_y) / p.mass
    dx[_VEL0 + 2] = (r20 * fx + r21 * fy + r22 * fz + p.gust_force_z) / p.mass - GRAVITY

    # rotation: I_h omega_dot = T + d_tau - K_r omega - omega x (I_h omega + h_r e_z) - dh_r/dt e_z
    wx, wy, wz = x[_OMEGA0], x[_OMEGA0 + 1], x[_OMEGA0 + 2]
    h_rotor = p.rotor_inertia * (w1 - w2 + w3 - w4)
    h_rotor_dot = p.rotor_inertia * (dx[_ROTOR0] - dx[_ROTOR0 + 1] + dx[_ROTOR0 + 2] - dx[_ROTOR0 + 3])
    hx, hy, hz = p.ixx * wx, p.iyy * wy, p.izz * wz + h_rotor
    tau_x = lb * (o4 - o2)
    tau_y = lb * (o3 - o1)
    tau_z = p.drag_torque * (o2 + o4 - o1 - o3)
    dx[_OMEGA0] = (tau_x + p.gust_torque_x - p.kr_x * wx - (wy * hz - wz * hy)) / p.ixx
    dx[_OMEGA0 + 1] = (tau_y + p.gust_torque_y - p.kr_y * wy - (wz * hx - wx * hz)) / p.iyy
    dx[_OMEGA0 + 2] = (tau_z + p.gust_torque_z - p.kr_z * wz - (wx * hy - wy * hx)
                       - p.rotor_reaction * h_rotor_dot) / p.izz

    # attitude kinematics dq/dt = q (x) (0, omega) / 2
    dx[_QUAT0] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    dx[_QUAT0 + 1] = 0.5 * (qw * wx + qy * wz - qz * wy)
    dx[_QUAT0 + 2] = 0.5 * (qw * wy - qx * wz + qz * wx)
    dx[_QUAT0 + 3] = 0.5 * (qw * wz + qx * wy - qy * wx)


@njit(cache=True)
def derivative(x, volts, p, resting):
    """dx/dt for state x under motor voltages volts (V); see derivative_into."""
    dx = np.empty(STATE_SIZE)
    derivative_into(x, volts, p, resting, dx)
    return dx


@njit(cache=True)
def is_resting(x, p):
    """True when the vehicle stands on the floor and its lift does not exceed its weight."""
    if x[_POS0 + 2] > p.rest_height + 1e-9:
        return False
    r22 = 1.0 - 2.0 * (x[_QUAT0 + 1] * x[_QUAT0 + 1] + x[_QUAT0 + 2] * x[_QUAT0 + 2])
    w1, w2, w3, w4 = x[_ROTOR0], x[_ROTOR0 + 1], x[_ROTOR0 + 2], x[_ROTOR0 + 3]
    lift = p.lift * (w1 * w1 + w2 * w2 + w3 * w3 + w4 * w4)
    return r22 * lift <= p.mass * GRAVITY


@njit(cache=True)
def _touch_down(x, p):
    """Perfectly inelastic floor contact: the vehicle stops, levels on its gear and keeps its yaw."""
    x[_POS0 + 2] = p.rest_height
    x[VEL] = 0.0
    x[OMEGA] = 0.0
    q = x[QUAT]
    psi = math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))
    x[_QUAT0] = math.cos(0.5 * psi)
    x[_QUAT0 + 1] = 0.0
    x[_QUAT0 + 2] = 0.0
    x[_QUAT0 + 3] = math.sin(0.5 * psi)


#: Rows of step_into's scratch (RK4_ROWS, STATE_SIZE): the four slopes k1..k4 and the trial state.
RK4_ROWS = 5


@njit(cache=True)
def step(x, volts, p, dt, substeps):
    """Advance state x by dt seconds with volts held (zero-order hold), in `substeps` RK4 steps.

    Voltages are saturated to [0, battery_volts]. Returns the new state (x is not modified).
    """
    u = np.empty(4)
    for k in range(4):
        u[k] = min(max(volts[k], 0.0), p.battery_volts)
    x = x.copy()
    step_into(x, u, p, dt, substeps, np.empty((RK4_ROWS, STATE_SIZE)))
    return x


@njit(cache=True)
def step_into(x, u, p, dt, substeps, scratch):
    """x <- x advanced by dt (s) in `substeps` RK4 steps with the voltages u (V, already saturated) held.

    scratch: (RK4_ROWS, STATE_SIZE), overwritten; nothing is allocated (the fleet's kernel, sim/fleet.py).
    """
    h = dt / substeps
    k1, k2, k3, k4, xt = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4]
    for _ in range(substeps):
        resting = is_resting(x, p)
        derivative_into(x, u, p, resting, k1)
        for i in range(STATE_SIZE):
            xt[i] = x[i] + 0.5 * h * k1[i]
        derivative_into(xt, u, p, resting, k2)
        for i in range(STATE_SIZE):
            xt[i] = x[i] + 0.5 * h * k2[i]
        derivative_into(xt, u, p, resting, k3)
        for i in range(STATE_SIZE):
            xt[i] = x[i] + h * k3[i]
        derivative_into(xt, u, p, resting, k4)
        for i in range(STATE_SIZE):
            x[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        qw, qx, qy, qz = x[_QUAT0], x[_QUAT0 + 1], x[_QUAT0 + 2], x[_QUAT0 + 3]
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        for i in range(_QUAT0, _QUAT0 + 4):
            x[i] /= norm
        for k in range(4):
            if x[_ROTOR0 + k] < 0.0:
                x[_ROTOR0 + k] = 0.0
        if x[_POS0 + 2] < p.rest_height:
            _touch_down(x, p)


def initial_state(p: QuadrotorParams, position=(0.0, 0.0, None), yaw: float = 0.0) -> np.ndarray:
    """A vehicle at rest, motors stopped; z defaults to standing on the floor."""
    x = np.zeros(STATE_SIZE)
    x[_POS0], x[_POS0 + 1] = position[0], position[1]
    x[_POS0 + 2] = p.rest_height if position[2] is None else position[2]
    x[_QUAT0] = math.cos(0.5 * yaw)
    x[_QUAT0 + 3] = math.sin(0.5 * yaw)
    return x


def as_params(p: QuadrotorParams) -> QuadrotorParams:
    """Coerce every field to float so numba compiles one specialisation."""
    return QuadrotorParams(*(float(v) for v in p))


N_PARAMS = len(QuadrotorParams._fields)
#: The packed parameters' last six: the disturbance d_F (N, K_E) and d_tau (N m, K_h), sim/gusts.py's GUST.
GUST_PARAMS = slice(QuadrotorParams._fields.index("gust_force_x"), N_PARAMS)
assert GUST_PARAMS.stop - GUST_PARAMS.start == 6


def pack(p: QuadrotorParams) -> np.ndarray:
    """Parameters as a float array: numba unboxes an array ~8x faster than a NamedTuple."""
    return np.array(p, dtype=float)


@njit(cache=True)
def unpack(packed):
    """The QuadrotorParams of `pack`, inside compiled code."""
    return QuadrotorParams(*to_fixed_tuple(packed, N_PARAMS))
