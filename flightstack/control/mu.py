"""The mu-synthesis controllers of section 2.5 on board: the shipped discrete state-space systems and their kernels.

`mu_controllers.json` (written by `quadstack design mu`) holds per channel the Tustin matrices at the control
period; this module needs only numpy and numba. Per channel and step k, with y_k the channel's inputs in the
order of its `inputs` (e.g. x: r_x^h, x^h, a_x^h, Theta, Theta'):
    u_k = C x_k + D y_k,    x_{k+1} = A x_k + B y_k.
Planar inputs are in the heading frame (2.69); Psi in rad, positions in m, accelerations in m/s^2.
"""

import json
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit

SHIPPED = Path(__file__).with_name("mu_controllers.json")


class DiscreteController(NamedTuple):
    """x_{k+1} = a x_k + b y_k, u_k = c x_k + d y_k (one output)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    inputs: tuple[str, ...]
    output: str


def load_controllers(path: Path = SHIPPED) -> dict[str, DiscreteController]:
    """The discrete controllers by channel ('x', 'y', 'z', 'psi') of a mu_controllers.json file."""
    data = json.loads(Path(path).read_text())
    controllers = {}
    for name, channel in data["channels"].items():
        m = channel["tustin"]
        controllers[name] = DiscreteController(*(np.ascontiguousarray(m[k], dtype=float) for k in "abcd"),
                                               tuple(channel["inputs"]), channel["output"])
    return controllers


def steady_state(controller: DiscreteController, inputs: np.ndarray) -> np.ndarray:
    """x_0 = (I - A)^+ B y_0: the state that the constant inputs y_0 hold still (bumpless start)."""
    n = controller.a.shape[0]
    return np.linalg.lstsq(np.eye(n) - controller.a, controller.b @ inputs, rcond=None)[0]


def bumpless_state(controller: DiscreteController, inputs: np.ndarray) -> np.ndarray:
    """The state nearest to holding still under y_0 whose output is zero: min |(I - A) x - B y_0| subject to
    C x + D y_0 = 0. The shipped controllers have no integral action (their DC gains from r and from the
    position differ by a fraction of a percent), so steady_state's output at r = position is not zero."""
    n = controller.a.shape[0]
    m = np.eye(n) - controller.a
    kkt = np.block([[m.T @ m, controller.c.T], [controller.c, np.zeros((1, 1))]])
    rhs = np.concatenate([m.T @ (controller.b @ inputs), -controller.d @ inputs])
    return np.linalg.lstsq(kkt, rhs, rcond=None)[0][:n]


@njit(cache=True)
def controller_step(a, b, c, d, state, inputs, scratch):
    """One control period: returns u_k and advances state (in place) to x_{k+1}. scratch: at least as long as
    state, overwritten (no allocation per step)."""
    n, m = a.shape[0], b.shape[1]
    out = 0.0
    for i in range(n):
        out += c[0, i] * state[i]
    for j in range(m):
        out += d[0, j] * inputs[j]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += a[i, j] * state[j]
        for j in range(m):
            acc += b[i, j] * inputs[j]
        scratch[i] = acc
    state[:] = scratch[:n]
    return out


@njit(cache=True)
def heading_frame(psi, east, north):
    """(2.69): a world-frame planar vector in the heading frame, R_Psi^T (east, north): (c e + s n, -s e + c n)."""
    c, s = math.cos(psi), math.sin(psi)
    return c * east + s * north, -s * east + c * north


@njit(cache=True)
def rotate_state_pairs(state_x, state_y, yaw_increment):
    """MU_XY_FRAME = 1: turn each (x_k, y_k) pair of K_x's and K_y's states into the heading frame that has
    turned by yaw_increment (rad), as heading_frame turns every planar input (valid because K_y = K_x on
    sign-flipped attitude inputs)."""
    c, s = math.cos(yaw_increment), math.sin(yaw_increment)
    for i in range(state_x.shape[0]):
        sx, sy = state_x[i], state_y[i]
        state_x[i] = c * sx + s * sy
        state_y[i] = -s * sx + c * sy
