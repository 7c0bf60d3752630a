"""Backstepping controller of section 2.4.1 in its three cascades (Fig. 2.1), as pure functions.

position (2.31), (2.37)-(2.39): reference xi_d and its derivatives -> lift f and attitude reference
attitude (2.42): eta_d and its derivatives -> torque T
allocation (2.48), derived from (2.8): (T, f) -> desired rotor speeds Omega_d
motors (2.46): Omega_d, dOmega_d/dt -> motor voltages u_m

`full_model` selects the model terms f_xi, f_eta, g_eta of (2.19)-(2.21) or the simplified ones of (2.43).
World frame z up; angles in radians; SI units.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit
from numba.np.unsafe.ndarray import to_fixed_tuple

from frames.constants import GRAVITY
from frames.rotations import cross, rates_to_body, rates_to_body_dot, rot_body_to_world
from packing.layout import Layout


class ControlConfig(NamedTuple):
    """Gains (Table 2.8 by default), on-board model and limits; built from the parameter registry.

    All fields are floats (flags are 0.0 / 1.0) so that the tuple packs into one float array.
    """

    pos_a1: float
    pos_a2: float
    att_a1: float
    att_a2: float
    mot_a1: float
    mot_a2: float
    mot_rate_tau: float
    full_model: float
    ref_acc_ff: float
    tilt_max: float
    lift_min: float
    mass: float
    arm: float
    lift_b: float
    drag_d: float
    ixx: float
    iyy: float
    izz: float
    rotor_inertia: float
    kt_xy: float
    kt_z: float
    kr_xy: float
    kr_z: float
    k_omega0: float
    k_omega1: float
    k_omega2: float
    k_u: float
    volts_max: float


N_CONFIG = len(ControlConfig._fields)


def pack(c: ControlConfig) -> np.ndarray:
    return np.array(c, dtype=float)


@njit(cache=True)
def unpack(packed):
    return ControlConfig(*to_fixed_tuple(packed, N_CONFIG))


@njit(cache=True)
def position_control(pos, vel, att, ref_pos, ref_vel, ref_acc, c):
    """(2.31) with (2.37)-(2.39). pos, vel: estimated xi, xi_dot (K_E); att: estimated (phi, theta, psi).

    Returns (lift f in N, phi_d, theta_d in rad). The tilt is limited to c.tilt_max, the lift to
    [c.lift_min, lift the rotors can give at c.volts_max].
    """
    q1 = ref_pos - pos
    q1_dot = ref_vel - vel
    k1 = 1.0 + c.pos_a2 * c.pos_a1
    k2 = c.pos_a2 + c.pos_a1
    v = k1 * q1 + k2 * q1_dot
    if c.ref_acc_ff > 0.5:
        v = v + ref_acc
    v[2] += GRAVITY  # -f_xi contains +G in both models
    if c.full_model > 0.5:  # -f_xi = G + R_t K_t R_t^T xi_dot / m  (2.19)
        r = rot_body_to_world(att[0], att[1], att[2])
        vb = r.T @ vel
        vb[0] *= c.kt_xy
        vb[1] *= c.kt_xy
        vb[2] *= c.kt_z
        v = v + (r @ vb) / c.mass
    phi, theta, psi = att[0], att[1], att[2]
    cc = max(math.cos(phi) * math.cos(theta), 0.5)
    omega_max = max_rotor_speed(c)
    lift_max = 4.0 * c.lift_b * omega_max * omega_max
    f = min(max(c.mass * v[2] / cc, c.lift_min), lift_max)
    ux = c.mass * v[0] / f
    uy = c.mass * v[1] / f
    sp, cp = math.sin(psi), math.cos(psi)
    s_phi = min(max(sp * ux - cp * uy, -1.0), 1.0)
    phi_d = min(max(math.asin(s_phi), -c.tilt_max), c.tilt_max)
    s_theta = min(max((cp * ux + sp * uy) / math.cos(phi_d), -1.0), 1.0)
    theta_d = min(max(math.asin(s_theta), -c.tilt_max), c.tilt_max)
    return f, phi_d, theta_d


@njit(cache=True)
def attitude_control(att, att_rate, ref_att, ref_rate, ref_acc, rotor_speeds, c):
    """(2.42): torque T (N m, K_h) from estimated eta, eta_dot and the attitude reference with derivatives.

    rotor_speeds (rad/s) give the rotors' angular momentum h_r = I_r (O1 - O2 + O3 - O4) along body z
    (the physical sign; see sim/dynamics.py on (2.10)).
    """
    q1 = ref_att - att
    q1_dot = ref_rate - att_rate
    k1 = 1.0 + c.att_a2 * c.att_a1
    k2 = c.att_a2 + c.att_a1
    v = k1 * q1 + k2 * q1_dot
    if c.ref_acc_ff > 0.5:
        v = v + ref_acc
    h_r = c.rotor_inertia * (rotor_speeds[0] - rotor_speeds[1] + rotor_speeds[2] - rotor_speeds[3])
    inertia = np.array([c.ixx, c.iyy, c.izz])
    if c.full_model > 0.5:  # T = I_h R_r v + I_h dR_r eta_dot + K_r omega + omega x (I_h omega + h_r)   (2.20)
        rr = rates_to_body(att[0], att[1])
        omega = rr @ att_rate
        rr_dot = rates_to_body_dot(att[0], att[1], att_rate[0], att_rate[1])
        torque = inertia * (rr @ v + rr_dot @ att_rate)
        torque[0] += c.kr_xy * omega[0]
        torque[1] += c.kr_xy * omega[1]
        torque[2] += c.kr_z * omega[2]
        spin = inertia * omega
        spin[2] += h_r
        return torque + cross(omega, spin)
    spin = inertia * att_rate  # simplified (2.43): T = I_h v + eta_dot x (I_h eta_dot + h_r)
    spin[2] += h_r
    return inertia * v + cross(att_rate, spin)


@njit(cache=True)
def allocation_matrix(c):
    """M of (2.8): (tau_x, tau_y, tau_z, f) = M @ (Omega_1^2, ..., Omega_4^2)."""
    lb = c.arm * c.lift_b
    d = c.drag_d
    b = c.lift_b
    return np.array(
        [
            [0.0, -lb, 0.0, lb],
            [-lb, 0.0, lb, 0.0],
            [-d, d, -d, d],
            [b, b, b, b],
        ]
    )


@njit(cache=True)
def allocate(torque, lift, c):
    """Omega^2 = M^-1 (T, f), (2.48) with the last column (4b)^-1 as (2.8) demands. May be negative."""
    lb2 = 1.0 / (2.0 * c.arm * c.lift_b)
    d4 = 1.0 / (4.0 * c.drag_d)
    b4 = 1.0 / (4.0 * c.lift_b)
    tx, ty, tz = torque[0], torque[1], torque[2]
    out = np.empty(4)
    out[0] = -lb2 * ty - d4 * tz + b4 * lift
    out[1] = -lb2 * tx + d4 * tz + b4 * lift
    out[2] = lb2 * ty - d4 * tz + b4 * lift
    out[3] = lb2 * tx + d4 * tz + b4 * lift
    return out


@njit(cache=True)
def max_rotor_speed(c):
    """Steady rotor speed at c.volts_max by (2.15) (rad/s)."""
    a = c.k_omega2
    b = c.k_omega1
    k = c.k_u * c.volts_max - c.k_omega0
    if a == 0.0:
        return k / b
    return (-b + math.sqrt(b * b + 4.0 * a * k)) / (2.0 * a)


@njit(cache=True)
def rotor_speed_reference(torque, lift, c):
    """Omega_d: element-wise square root of (2.48), each clipped to [0, max_rotor_speed]."""
    sq = allocate(torque, lift, c)
    top = max_rotor_speed(c)
    out = np.empty(4)
    for k in range(4):
        out[k] = min(math.sqrt(max(sq[k], 0.0)), top)
    return out


@njit(cache=True)
def motor_control(ref_speed, ref_speed_rate, speeds, c):
    """(2.46): motor voltages (V) in [0, volts_max] from Omega_d, dOmega_d/dt and measured Omega.

    (2.46) holds q_m1_dot = dOmega_d/dt - dOmega/dt, and dOmega/dt itself depends on u_m through (2.18).
    Solved for u_m at the same instant this is
        u_m = g_m^-1 [dOmega_d/dt - f_m + (I + A_m2 + A_m1)^-1 (I + A_m2 A_m1) q_m1],
    the factor of (2.49), so the rotor error decays at (1 + a1 a2) / (1 + a1 + a2). (Taking dOmega/dt from
    the previous step's voltage instead makes a recursion with pole -(a1 + a2): unstable above 1.)
    """
    q1 = ref_speed - speeds
    f_m = -c.k_omega0 - c.k_omega1 * speeds - c.k_omega2 * speeds * speeds
    rate = (1.0 + c.mot_a2 * c.mot_a1) / (1.0 + c.mot_a2 + c.mot_a1)
    u = (ref_speed_rate - f_m + rate * q1) / c.k_u
    for k in range(4):
        u[k] = min(max(u[k], 0.0), c.volts_max)
    return u


#: ControlMemory's buffer: the last Omega_d (rad/s; NaN: none yet), the filtered dOmega_d/dt (rad/s^2).
MEMORY = Layout([("speed_ref", 4), ("speed_ref_rate", 4)], size=8)


class ControlMemory:
    """What the cascades remember between steps (updated in place by `control_step`): named views into
    one buffer (the MEMORY layout)."""

    def __init__(self, buffer: np.ndarray | None = None):
        """buffer: a MEMORY-layout view to work in (a fleet's row); default its own."""
        self.buffer = np.zeros(MEMORY.size) if buffer is None else buffer
        self.speed_ref = self.buffer[MEMORY["speed_ref"]]
        self.speed_ref_rate = self.buffer[MEMORY["speed_ref_rate"]]
        self.reset()

    def reset(self):
        self.speed_ref[:] = np.nan
        self.speed_ref_rate[:] = 0.0


@njit(cache=True)
def control_step(est_pos, est_vel, est_att, est_att_rate, rotor_speeds, reference, mem_speed_ref,
                 mem_speed_ref_rate, dt, c):
    """One 10 ms step through all three cascades; the memory arrays are updated in place.

    reference: (3, 4) prefilter state, rows value / rate / acceleration, columns x, y, z, yaw.
    Returns (volts, lift, torque, att_ref).

    Roll and pitch references come from the position loop with no rate or acceleration of their own
    (differencing them amplifies the estimate noise by 1/Ts^2: 50 rad/s^2 of reference acceleration from
    5 mrad of noise); the yaw reference brings its exact rates from the prefilter. Then drive_motors.
    """
    lift, phi_d, theta_d = position_control(est_pos, est_vel, est_att, reference[0, 0:3], reference[1, 0:3],
                                            reference[2, 0:3], c)
    att_ref = np.array([phi_d, theta_d, reference[0, 3]])
    att_ref_rate = np.zeros(3)
    att_ref_acc = np.zeros(3)
    att_ref_rate[2] = reference[1, 3]
    att_ref_acc[2] = reference[2, 3]
    torque = attitude_control(est_att, est_att_rate, att_ref, att_ref_rate, att_ref_acc, rotor_speeds, c)
    volts = drive_motors(torque, lift, rotor_speeds, mem_speed_ref, mem_speed_ref_rate, dt, c)
    return volts, lift, torque, att_ref


@njit(cache=True)
def drive_motors(torque, lift, rotor_speeds, mem_speed_ref, mem_speed_ref_rate, dt, c):
    """Allocation (2.48) and motor loop (2.46): motor voltages (V) for torque T (N m, K_h) and lift f (N).

    dOmega_d/dt, fed forward by (2.46), is the backward difference of Omega_d through a first-order low-pass
    of time constant c.mot_rate_tau; the memory arrays are updated in place.
    """
    speed_ref = rotor_speed_reference(torque, lift, c)
    if not math.isnan(mem_speed_ref[0]):
        alpha = dt / (c.mot_rate_tau + dt)
        for k in range(4):
            mem_speed_ref_rate[k] += alpha * ((speed_ref[k] - mem_speed_ref[k]) / dt - mem_speed_ref_rate[k])
    volts = motor_control(speed_ref, mem_speed_ref_rate, rotor_speeds, c)
    mem_speed_ref[:] = speed_ref
    return volts
