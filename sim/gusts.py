"""Indoor airflow on the vehicle: the force (N, K_E) and torque (N m, K_h) disturbances the mu design assumes
((2.88), Table 2.5), as a random process of a seed and the simulated time alone, so that every controller flown
on one seed meets the same gusts.

Model: each of the six axes is an independent first-order Gauss-Markov (Ornstein-Uhlenbeck) process,
    dd/dt = -d / T + sigma sqrt(2 / T) w(t),   w white, unit intensity,
with correlation time T = 1 / w_d = 0.5 s, the pole of the design's disturbance weight
W_d(s) = k (0.05 s + 1) / (0.5 s + 1): below 20 rad/s its spectrum has W_d's shape. W_d's zero at 20 rad/s (a
floor at 0.1 k at high frequency) is left out: it keeps the H-infinity problem regular and is no airflow;
white noise through it would add a jump of 0.1 k from one control period to the next. Dryden's spectra are not
used: they turn turbulence frozen in space into time through the airspeed, and a vehicle hovering indoors has
none. k is the weight's DC gain per axis: 0.4 N in x and y (2.88), 0.25 N in z, 0.25 N m in roll and pitch
(2.88), 0.01 N m in yaw (Table 2.5; 10 % of u'_max and tau_z,max). As sim/sensors.py reads Table 2.7's noise
ranges, k is the 3 sigma band: sigma = k / 3, and the value is clipped to +-k (0.27 % of the time), so that k
bounds it. (The shipped x/y mu design weights a tenth of (2.88)'s torque, 0.025 N m: README, "Torque
disturbance"; the gusts keep the thesis's airflow.)

The process is sampled exactly on a grid of HOLD_NS (one control period; the world holds each value over its
advance): d_{n+1} = a d_n + sigma sqrt(1 - a^2) e_n, a = exp(-h / T), e_n standard normal, the state before
the first sample drawn from the stationary law. Samples are made in blocks from one seeded Generator; `at` is a function of the time alone
(asked for an earlier block, the process is made again from the seed).
"""

import math
from typing import NamedTuple, Sequence

import numpy as np
from numba import njit

from packing.layout import Layout

#: A gust sample: force in K_E (N), torque in K_h (N m).
GUST = Layout([("force", 3), ("torque", 3)], size=6)
#: Hold of each sample: the control period (flightstack/config.py), over which the world holds its inputs.
HOLD_NS = 10_000_000
#: Samples made at once (41 s of gusts).
BLOCK = 4096
#: Mixed into the seed so that gusts of seed S draw a stream of their own (not the world's of seed S).
_STREAM = 0x67757374  # "gust"


class GustSpec(NamedTuple):
    """The process's constants (see the module docstring)."""

    correlation_time_s: float = 0.5  # T = 1 / w_d of (2.88)
    force_bound_n: tuple = (0.4, 0.4, 0.25)  # k per K_E axis: 3 sigma and the clip
    torque_bound_nm: tuple = (0.25, 0.25, 0.01)  # k per K_h axis


@njit(cache=True)
def gauss_markov_into(state, normals, decay, sigma, bounds, out):
    """out[n] <- the clipped process at sample n of a block, state (6,) <- its last unclipped value, in place.

    state: the unclipped value before the block; normals (n, 6) standard normal; decay: a = exp(-h / T);
    sigma, bounds (6,): standard deviation and clip per axis."""
    drive = math.sqrt(1.0 - decay * decay)
    for n in range(normals.shape[0]):
        for i in range(6):
            state[i] = decay * state[i] + drive * sigma[i] * normals[n, i]
            out[n, i] = min(max(state[i], -bounds[i]), bounds[i])


class Gusts:
    """The gusts of one seed: `at(time_ns)` is the (6,) sample of GUST held at that simulated time."""

    def __init__(self, seed: int | Sequence[int], spec: GustSpec = GustSpec()):
        self.spec = spec
        self._entropy = [_STREAM, *np.atleast_1d(seed).tolist()]
        self.bounds = GUST.pack(force=spec.force_bound_n, torque=spec.torque_bound_nm)
        self.sigma = self.bounds / 3.0
        self._decay = math.exp(-HOLD_NS * 1e-9 / spec.correlation_time_s)
        self._restart()

    def _restart(self) -> None:
        self._rng = np.random.default_rng(np.random.SeedSequence(self._entropy))
        self._state = self.sigma * self._rng.standard_normal(GUST.size)  # stationary start
        self._values = np.empty((0, GUST.size))
        self._first = -BLOCK  # sample index of self._values[0]; none made yet

    def _next_block(self) -> None:
        values = np.empty((BLOCK, GUST.size))  # a new array: views of the last block stay valid
        gauss_markov_into(self._state, self._rng.standard_normal((BLOCK, GUST.size)), self._decay, self.sigma,
                          self.bounds, values)
        values.flags.writeable = False
        self._values = values
        self._first += BLOCK

    def at(self, time_ns: int) -> np.ndarray:
        """The sample held at time_ns (>= 0): force (N, K_E), torque (N m, K_h), a read-only view."""
        n = time_ns // HOLD_NS
        if n < self._first:
            self._restart()
        while n >= self._first + BLOCK:
            self._next_block()
        return self._values[n - self._first]
