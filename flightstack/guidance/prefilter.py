"""Reference prefilter W_f(s) = 1 / (T_f s + 1)^3 of (2.94), one per channel, discretised exactly.

Each channel's state is (y, dy/dt, d2y/dt2), so the filter also delivers the smooth first and second
derivatives that the controllers feed forward. The discretisation holds the input over each step
(zero-order hold), which is what happens on board.
"""

import numpy as np
from numba import njit
from scipy.linalg import expm


def third_order_lag(tf: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd) of x' = A x + B u for 1/(tf s + 1)^3 in phase-variable form, x = (y, y', y'')."""
    a = np.array(
        [
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [-1.0 / tf**3, -3.0 / tf**2, -3.0 / tf],
        ]
    )
    b = np.array([0.0, 0.0, 1.0 / tf**3])
    m = np.zeros((4, 4))
    m[:3, :3] = a * dt
    m[:3, 3] = b * dt
    e = expm(m)
    return e[:3, :3], e[:3, 3]


@njit(cache=True)
def prefilter_step(state, a, b, target):
    """state (3, 4) <- one step toward target (4,), in place. a: (4, 3, 3), b: (3, 4) per channel."""
    for ch in range(4):
        y0, y1, y2 = state[0, ch], state[1, ch], state[2, ch]
        for i in range(3):
            state[i, ch] = b[i, ch] * target[ch] + a[ch, i, 0] * y0 + a[ch, i, 1] * y1 + a[ch, i, 2] * y2


class Prefilter:
    """Channels x, y, z (time constant tf_pos) and yaw (tf_yaw)."""

    def __init__(self, tf_pos: float, tf_yaw: float, dt: float, state: np.ndarray | None = None):
        """state: a (3, 4) view to work in (a fleet's row); default its own."""
        self.dt = dt
        self.state = np.zeros((3, 4)) if state is None else state  # rows: value, rate, acceleration; x, y, z, yaw
        self.set_time_constants(tf_pos, tf_yaw)

    def set_time_constants(self, tf_pos: float, tf_yaw: float) -> None:
        ap, bp = third_order_lag(tf_pos, self.dt)
        ay, by = third_order_lag(tf_yaw, self.dt)
        self.a = np.ascontiguousarray(np.stack([ap, ap, ap, ay]))  # (4, 3, 3)
        self.b = np.ascontiguousarray(np.stack([bp, bp, bp, by], axis=1))  # (3, 4)
        self.tf_pos, self.tf_yaw = tf_pos, tf_yaw

    def reset(self, position, yaw: float) -> None:
        """At rest at the given reference."""
        self.state[:] = 0.0
        self.state[0, :3] = position
        self.state[0, 3] = yaw

    def step(self, target_position, target_yaw: float) -> np.ndarray:
        """Advance one step toward the (step) target; returns the (3, 4) state."""
        prefilter_step(self.state, self.a, self.b, np.append(np.asarray(target_position, float), target_yaw))
        return self.state
