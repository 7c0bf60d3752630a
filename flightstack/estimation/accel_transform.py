"""The middle block of Fig. 2.2: accelerometer reading in K_s to body acceleration a_t in K_h, (2.64).

a_t = A_s a_s - beta x p_s - omega x (omega x p_s) - R_t^T G

The sign of the gravity term differs from (2.64) as printed (+R_t^T G) because our accelerometer, like a
real one, measures specific force (+g up at rest) where (2.61) models it as reading -g.
"""

from numba import njit

from frames.constants import GRAVITY
from frames.rotations import cross


@njit(cache=True)
def transformed_acceleration(accel_s, omega, beta, rot, mount_rot, mount_pos):
    """a_t (m/s^2, K_h). omega, beta: body rate and angular acceleration; rot: R_t (body to world)."""
    lever = cross(beta, mount_pos) + cross(omega, cross(omega, mount_pos))
    gravity_body = rot[2, :] * GRAVITY
    return mount_rot @ accel_s - lever - gravity_body
