"""Levant's robust exact differentiator ([39], first order), per channel, discretised with explicit Euler.

    dz0/dt = -lambda1 L^(1/2) |z0 - f|^(1/2) sign(z0 - f) + z1
    dz1/dt = -lambda0 L sign(z0 - f)

z1 converges in finite time to df/dt when |d2f/dt2| <= L. lambda1 = 1.5, lambda0 = 1.1 are Levant's
recommended coefficients. State: array (channels, 2) of (z0, z1).
"""

import math

import numpy as np
from numba import njit

LAMBDA1 = 1.5
LAMBDA0 = 1.1


@njit(cache=True)
def differentiator_step(state, signal, lipschitz, dt):
    """One step, state updated in place. A channel whose z0 is NaN starts at the signal, rate 0."""
    sqrt_l = math.sqrt(lipschitz)
    for i in range(state.shape[0]):
        z0, z1 = state[i, 0], state[i, 1]
        if math.isnan(z0):
            state[i, 0] = signal[i]
            state[i, 1] = 0.0
            continue
        e = z0 - signal[i]
        s = 1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0)
        state[i, 0] = z0 + dt * (-LAMBDA1 * sqrt_l * math.sqrt(abs(e)) * s + z1)
        state[i, 1] = z1 + dt * (-LAMBDA0 * lipschitz * s)


def new_differentiator(channels: int) -> np.ndarray:
    return np.full((channels, 2), np.nan)
