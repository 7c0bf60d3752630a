"""The middle block of Fig. 2.2: accelerometer reading in K_s to body acceleration a_t in K_h, (2.64).

a_t = A_s a_s - beta x p_s - omega x (omega x p_s) - R_t^T G

The sign of the gravity term differs from (2.64) as printed (+R_t^T G) because our accelerometer, like a
real one, measures specific force (+g up at rest) where (2.61) models it as reading -g.
"""

from numba import njit

from frames.constants import GRAVITY


@njit(cache=True)
def transformed_acceleration(accel_s, omega, beta, rot, mount_rot, mount_pos, out):
    """a_t (m/s^2, K_h) to out (3,). omega, beta: body rate and angular acceleration; rot: R_t (body to world)."""
    w0, w1, w2 = omega[0], omega[1], omega[2]
    p0, p1, p2 = mount_pos[0], mount_pos[1], mount_pos[2]
    c0, c1, c2 = w1 * p2 - w2 * p1, w2 * p0 - w0 * p2, w0 * p1 - w1 * p0  # omega x p_s
    lever0 = beta[1] * p2 - beta[2] * p1 + (w1 * c2 - w2 * c1)
    lever1 = beta[2] * p0 - beta[0] * p2 + (w2 * c0 - w0 * c2)
    lever2 = beta[0] * p1 - beta[1] * p0 + (w0 * c1 - w1 * c0)
    a0, a1, a2 = accel_s[0], accel_s[1], accel_s[2]
    out[0] = mount_rot[0, 0] * a0 + mount_rot[0, 1] * a1 + mount_rot[0, 2] * a2 - lever0 - rot[2, 0] * GRAVITY
    out[1] = mount_rot[1, 0] * a0 + mount_rot[1, 1] * a1 + mount_rot[1, 2] * a2 - lever1 - rot[2, 1] * GRAVITY
    out[2] = mount_rot[2, 0] * a0 + mount_rot[2, 1] * a1 + mount_rot[2, 2] * a2 - lever2 - rot[2, 2] * GRAVITY
