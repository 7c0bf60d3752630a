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
from frames.rotations import rot_body_to_world_into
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
def position_control(pos, vel, att, ref_pos, ref_vel, ref_acc, c, rot):
    """(2.31) with (2.37)-(2.39). pos, vel: estimated xi, xi_dot (K_E); att: estimated (phi, theta, psi);
    rot: (3, 3) scratch (R_t goes there).

    Returns (lift f in N, phi_d, theta_d in rad). The tilt is limited to c.tilt_max, the lift to
    [c.lift_min, lift the rotors can give at c.volts_max].
    """
    k1 = 1.0 + c.pos_a2 * c.pos_a1
    k2 = c.pos_a2 + c.pos_a1
    v0 = k1 * (ref_pos[0] - pos[0]) + k2 * (ref_vel[0] - vel[0])
    v1 = k1 * (ref_pos[1] - pos[1]) + k2 * (ref_vel[1] - vel[1])
    v2 = k1 * (ref_pos[2] - pos[2]) + k2 * (ref_vel[2] - vel[2])
    if c.ref_acc_ff > 0.5:
        v0, v1, v2 = v0 + ref_acc[0], v1 + ref_acc[1], v2 + ref_acc[2]
    v2 += GRAVITY  # -f_xi contains +G in both models
    if c.full_model > 0.5:  # -f_xi = G + R_t K_t R_t^T xi_dot / m  (2.19)
        rot_body_to_world_into(rot, att[0], att[1], att[2])
        vb0 = (rot[0, 0] * vel[0] + rot[1, 0] * vel[1] + rot[2, 0] * vel[2]) * c.kt_xy
        vb1 = (rot[0, 1] * vel[0] + rot[1, 1] * vel[1] + rot[2, 1] * vel[2]) * c.kt_xy
        vb2 = (rot[0, 2] * vel[0] + rot[1, 2] * vel[1] + rot[2, 2] * vel[2]) * c.kt_z
        v0 += (rot[0, 0] * vb0 + rot[0, 1] * vb1 + rot[0, 2] * vb2) / c.mass
        v1 += (rot[1, 0] * vb0 + rot[1, 1] * vb1 + rot[1, 2] * vb2) / c.mass
        v2 += (rot[2, 0] * vb0 + rot[2, 1] * vb1 + rot[2, 2] * vb2) / c.mass
    phi, theta, psi = att[0], att[1], att[2]
    cc = max(math.cos(phi) * math.cos(theta), 0.5)
    omega_max = max_rotor_speed(c)
    lift_max = 4.0 * c.lift_b * omega_max * omega_max
    f = min(max(c.mass * v2 / cc, c.lift_min), lift_max)
    ux = c.mass * v0 / f
    uy = c.mass * v1 / f
    sp, cp = math.sin(psi), math.cos(psi)
    s_phi = min(max(sp * ux - cp * uy, -1.0), 1.0)
    phi_d = min(max(math.asin(s_phi), -c.tilt_max), c.tilt_max)
    s_theta = min(max((cp * ux + sp * uy) / math.cos(phi_d), -1.0), 1.0)
    theta_d = min(max(math.asin(s_theta), -c.tilt_max), c.tilt_max)
    return f, phi_d, theta_d


@njit(cache=True)
def attitude_control(att, att_rate, ref_att, ref_rate, ref_acc, rotor_speeds, c, torque):
    """(2.42): torque T (N m, K_h) to `torque` (3,) from estimated eta, eta_dot and the attitude reference with
    derivatives.

    rotor_speeds (rad/s) give the rotors' angular momentum h_r = I_r (O1 - O2 + O3 - O4) along body z
    (the physical sign; see sim/dynamics.py on (2.10)).
    """
    k1 = 1.0 + c.att_a2 * c.att_a1
    k2 = c.att_a2 + c.att_a1
    v0 = k1 * (ref_att[0] - att[0]) + k2 * (ref_rate[0] - att_rate[0])
    v1 = k1 * (ref_att[1] - att[1]) + k2 * (ref_rate[1] - att_rate[1])
    v2 = k1 * (ref_att[2] - att[2]) + k2 * (ref_rate[2] - att_rate[2])
    if c.ref_acc_ff > 0.5:
        v0, v1, v2 = v0 + ref_acc[0], v1 + ref_acc[1], v2 + ref_acc[2]
    h_r = c.rotor_inertia * (rotor_speeds[0] - rotor_speeds[1] + rotor_speeds[2] - rotor_speeds[3])
    d0, d1, d2 = att_rate[0], att_rate[1], att_rate[2]
    if c.full_model > 0.5:  # T = I_h R_r v + I_h dR_r eta_dot + K_r omega + omega x (I_h omega + h_r)   (2.20)
        sf, cf = math.sin(att[0]), math.cos(att[0])
        st, ct = math.sin(att[1]), math.cos(att[1])
        # omega = R_r eta_dot (2.3); R_r v; dR_r/dt eta_dot (2.5): frames.rotations' rates_to_body(_dot) written out
        o0, o1, o2 = d0 - st * d2, cf * d1 + sf * ct * d2, -sf * d1 + cf * ct * d2
        rv0, rv1, rv2 = v0 - st * v2, cf * v1 + sf * ct * v2, -sf * v1 + cf * ct * v2
        rd0 = -ct * d1 * d2
        rd1 = -sf * d0 * d1 + (cf * ct * d0 - sf * st * d1) * d2
        rd2 = -cf * d0 * d1 + (-sf * ct * d0 - cf * st * d1) * d2
        s0, s1, s2 = c.ixx * o0, c.iyy * o1, c.izz * o2 + h_r
        torque[0] = c.ixx * (rv0 + rd0) + c.kr_xy * o0 + (o1 * s2 - o2 * s1)
        torque[1] = c.iyy * (rv1 + rd1) + c.kr_xy * o1 + (o2 * s0 - o0 * s2)
        torque[2] = c.izz * (rv2 + rd2) + c.kr_z * o2 + (o0 * s1 - o1 * s0)
        return
    s0, s1, s2 = c.ixx * d0, c.iyy * d1, c.izz * d2 + h_r  # simplified (2.43): T = I_h v + eta_dot x (I_h eta_dot + h_r)
    torque[0] = c.ixx * v0 + (d1 * s2 - d2 * s1)
    torque[1] = c.iyy * v1 + (d2 * s0 - d0 * s2)
    torque[2] = c.izz * v2 + (d0 * s1 - d1 * s0)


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
def _squared_speeds(torque, lift, c):
    """(Omega_1^2, ..., Omega_4^2) = M^-1 (T, f), (2.48) with the last column (4b)^-1 as (2.8) demands."""
    lb2 = 1.0 / (2.0 * c.arm * c.lift_b)
    d4 = 1.0 / (4.0 * c.drag_d)
    b4 = 1.0 / (4.0 * c.lift_b)
    tx, ty, tz = torque[0], torque[1], torque[2]
    return (-lb2 * ty - d4 * tz + b4 * lift, -lb2 * tx + d4 * tz + b4 * lift, lb2 * ty - d4 * tz + b4 * lift,
            lb2 * tx + d4 * tz + b4 * lift)


@njit(cache=True)
def allocate(torque, lift, c):
    """Omega^2 = M^-1 (T, f), (2.48) with the last column (4b)^-1 as (2.8) demands. May be negative."""
    out = np.empty(4)
    out[0], out[1], out[2], out[3] = _squared_speeds(torque, lift, c)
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
    out = np.empty(4)
    _rotor_speed_reference_into(out, torque, lift, c)
    return out


@njit(cache=True)
def _rotor_speed_reference_into(out, torque, lift, c):
    sq = _squared_speeds(torque, lift, c)
    top = max_rotor_speed(c)
    for k in range(4):
        out[k] = min(math.sqrt(max(sq[k], 0.0)), top)


@njit(cache=True)
def motor_control(ref_speed, ref_speed_rate, speeds, c, volts):
    """(2.46): motor voltages (V) in [0, volts_max] to `volts` (4,) from Omega_d, dOmega_d/dt and measured Omega.

    (2.46) holds q_m1_dot = dOmega_d/dt - dOmega/dt, and dOmega/dt itself depends on u_m through (2.18).
    Solved for u_m at the same instant this is
        u_m = g_m^-1 [dOmega_d/dt - f_m + (I + A_m2 + A_m1)^-1 (I + A_m2 A_m1) q_m1],
    the factor of (2.49), so the rotor error decays at (1 + a1 a2) / (1 + a1 + a2). (Taking dOmega/dt from
    the previous step's voltage instead makes a recursion with pole -(a1 + a2): unstable above 1.)
    """
    rate = (1.0 + c.mot_a2 * c.mot_a1) / (1.0 + c.mot_a2 + c.mot_a1)
    for k in range(4):
        speed = speeds[k]
        f_m = -c.k_omega0 - c.k_omega1 * speed - c.k_omega2 * speed * speed
        u = (ref_speed_rate[k] - f_m + rate * (ref_speed[k] - speed)) / c.k_u
        volts[k] = min(max(u, 0.0), c.volts_max)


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
                 mem_speed_ref_rate, dt, c, volts, torque, att_ref, work):
    """One 10 ms step through all three cascades; the memory arrays are updated in place.

    reference: (3, 4) prefilter state, rows value / rate / acceleration, columns x, y, z, yaw. The motor
    voltages (V), torque (N m, K_h) and attitude reference (rad) go to volts (4,), torque (3,), att_ref (3,);
    work: at least 15 floats of scratch. Returns the lift (N).

    Roll and pitch references come from the position loop with no rate or acceleration of their own
    (differencing them amplifies the estimate noise by 1/Ts^2: 50 rad/s^2 of reference acceleration from
    5 mrad of noise); the yaw reference brings its exact rates from the prefilter. Then drive_motors.
    """
    lift, phi_d, theta_d = position_control(est_pos, est_vel, est_att, reference[0, 0:3], reference[1, 0:3],
                                            reference[2, 0:3], c, work[0:9].reshape(3, 3))
    att_ref[0], att_ref[1], att_ref[2] = phi_d, theta_d, reference[0, 3]
    att_ref_rate, att_ref_acc = work[9:12], work[12:15]
    att_ref_rate[0], att_ref_rate[1], att_ref_rate[2] = 0.0, 0.0, reference[1, 3]
    att_ref_acc[0], att_ref_acc[1], att_ref_acc[2] = 0.0, 0.0, reference[2, 3]
    attitude_control(est_att, est_att_rate, att_ref, att_ref_rate, att_ref_acc, rotor_speeds, c, torque)
    drive_motors(torque, lift, rotor_speeds, mem_speed_ref, mem_speed_ref_rate, dt, c, volts)
    return lift


@njit(cache=True)
def drive_motors(torque, lift, rotor_speeds, mem_speed_ref, mem_speed_ref_rate, dt, c, volts):
    """Allocation (2.48) and motor loop (2.46): motor voltages (V) to volts (4,) for torque T (N m, K_h) and
    lift f (N).

    dOmega_d/dt, fed forward by (2.46), is the backward difference of Omega_d through a first-order low-pass
    of time constant c.mot_rate_tau; the memory arrays are updated in place (mem_speed_ref to the new Omega_d).
    """
    if math.isnan(mem_speed_ref[0]):
        _rotor_speed_reference_into(mem_speed_ref, torque, lift, c)
    else:
        previous0, previous1, previous2, previous3 = mem_speed_ref[0], mem_speed_ref[1], mem_speed_ref[2], \
            mem_speed_ref[3]
        _rotor_speed_reference_into(mem_speed_ref, torque, lift, c)
        alpha = dt / (c.mot_rate_tau + dt)
        for k, previous in enumerate((previous0, previous1, previous2, previous3)):
            mem_speed_ref_rate[k] += alpha * ((mem_speed_ref[k] - previous) / dt - mem_speed_ref_rate[k])
    motor_control(mem_speed_ref, mem_speed_ref_rate, rotor_speeds, c, volts)
