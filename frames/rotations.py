"""Rotation matrices of the thesis (2.1)-(2.5), quaternions and angle helpers.

All functions are numba-compiled and allocation-light: they are called in every physics substep.
R_t maps body (K_h) coordinates to world (K_E) coordinates; R_r maps RPY rates to body rates.
"""

import math

import numpy as np
from numba import njit


@njit(cache=True)
def rot_body_to_world(phi, theta, psi):
    """R_t of (2.1): body-to-world rotation for roll phi, pitch theta, yaw psi (rad)."""
    r = np.empty((3, 3))
    rot_body_to_world_into(r, phi, theta, psi)
    return r


@njit(cache=True)
def rot_body_to_world_into(r, phi, theta, psi):
    """R_t of (2.1) written into r (3, 3): no allocation (the flight stack's per-step kernels)."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    sp, cp = math.sin(psi), math.cos(psi)
    r[0, 0] = ct * cp
    r[0, 1] = sf * st * cp - cf * sp
    r[0, 2] = cf * st * cp + sf * sp
    r[1, 0] = ct * sp
    r[1, 1] = sf * st * sp + cf * cp
    r[1, 2] = cf * st * sp - sf * cp
    r[2, 0] = -st
    r[2, 1] = sf * ct
    r[2, 2] = cf * ct


@njit(cache=True)
def rates_to_body(phi, theta):
    """R_r of (2.3): omega = R_r(phi, theta) @ eta_dot."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    r = np.zeros((3, 3))
    r[0, 0] = 1.0
    r[0, 2] = -st
    r[1, 1] = cf
    r[1, 2] = sf * ct
    r[2, 1] = -sf
    r[2, 2] = cf * ct
    return r


@njit(cache=True)
def body_to_rates(phi, theta):
    """R_r^-1 of (2.4): eta_dot = R_r^-1(phi, theta) @ omega. Singular at theta = +-pi/2."""
    sf, cf = math.sin(phi), math.cos(phi)
    ct = math.cos(theta)
    tt = math.tan(theta)
    r = np.zeros((3, 3))
    r[0, 0] = 1.0
    r[0, 1] = sf * tt
    r[0, 2] = cf * tt
    r[1, 1] = cf
    r[1, 2] = -sf
    r[2, 1] = sf / ct
    r[2, 2] = cf / ct
    return r


@njit(cache=True)
def rates_to_body_dot(phi, theta, phi_dot, theta_dot):
    """dR_r/dt = dR_r/dphi * phi_dot + dR_r/dtheta * theta_dot, the matrix in (2.5), (2.11), (2.20)."""
    sf, cf = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    r = np.zeros((3, 3))
    r[0, 2] = -ct * theta_dot
    r[1, 1] = -sf * phi_dot
    r[1, 2] = cf * ct * phi_dot - sf * st * theta_dot
    r[2, 1] = -cf * phi_dot
    r[2, 2] = -sf * ct * phi_dot - cf * st * theta_dot
    return r


@njit(cache=True)
def skew(v):
    """[v x] of (2.68): skew(v) @ w == cross(v, w)."""
    s = np.zeros((3, 3))
    s[0, 1] = -v[2]
    s[0, 2] = v[1]
    s[1, 0] = v[2]
    s[1, 2] = -v[0]
    s[2, 0] = -v[1]
    s[2, 1] = v[0]
    return s


@njit(cache=True)
def cross(a, b):
    """a x b for 3-vectors, without numpy's dispatch overhead."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@njit(cache=True)
def quat_from_euler(phi, theta, psi):
    """Unit quaternion (w, x, y, z) of the rotation R_t(phi, theta, psi) (Z-Y-X order)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    q = np.empty(4)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy
    return q


@njit(cache=True)
def rot_from_quat(q):
    """Body-to-world rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[0, 1] = 2.0 * (x * y - w * z)
    r[0, 2] = 2.0 * (x * z + w * y)
    r[1, 0] = 2.0 * (x * y + w * z)
    r[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[1, 2] = 2.0 * (y * z - w * x)
    r[2, 0] = 2.0 * (x * z - w * y)
    r[2, 1] = 2.0 * (y * z + w * x)
    r[2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return r


@njit(cache=True)
def euler_from_quat(q):
    """(phi, theta, psi) of a unit quaternion; psi in (-pi, pi]."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    s = min(1.0, max(-1.0, s))
    theta = math.asin(s)
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    out = np.empty(3)
    out[0] = phi
    out[1] = theta
    out[2] = psi
    return out


@njit(cache=True)
def quats_from_eulers(eulers):
    """quat_from_euler of each row of eulers (n, 3), rad: (n, 4) quaternions (w, x, y, z)."""
    out = np.empty((eulers.shape[0], 4))
    for k in range(eulers.shape[0]):
        out[k] = quat_from_euler(eulers[k, 0], eulers[k, 1], eulers[k, 2])
    return out


@njit(cache=True)
def eulers_from_quats(quats):
    """euler_from_quat of each row of quats (n, 4), (w, x, y, z): (n, 3) angles, rad."""
    out = np.empty((quats.shape[0], 3))
    for k in range(quats.shape[0]):
        out[k] = euler_from_quat(quats[k])
    return out


@njit(cache=True)
def wrap_pi(angle):
    """angle wrapped into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
