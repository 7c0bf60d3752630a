"""Mu upper bounds of the closed loop N = F_l(P, K) with slycot's ab13md (Fan, Tits and Doyle), per frequency.

Delta = diag(the channel's 1 x 1 uncertainty blocks, Delta_p), Delta_p a full complex block of size dim(w);
e is padded with zero rows to dim(w) so that Delta_p is square. Robust performance: mu < 1 at every frequency.
reference_floor is a lower bound of mu that no controller beats, from P alone.
"""

from dataclasses import dataclass

import numpy as np
import slycot

from flightstack.control.mu_design.lti import frequency_response, lower_lft
from flightstack.control.mu_design.plants import GeneralisedPlant

#: 1e-3 .. 1e3 rad/s, about 27 points a decade.
OMEGA = np.logspace(-3.0, 3.0, 161)


@dataclass(frozen=True)
class MuAnalysis:
    omega: np.ndarray  # rad/s
    mixed: np.ndarray | None  # upper bound per frequency, real parameters real (None: not computed)
    complex: np.ndarray  # upper bound per frequency, every block complex
    scales: np.ndarray  # (len(omega), n_delta): the complex bound's D of each block, over Delta_p's

    @property
    def mu_mixed(self) -> float:
        return float(self.mixed.max()) if self.mixed is not None else float("nan")

    @property
    def mu_complex(self) -> float:
        return float(self.complex.max())


def padded_response(plant: GeneralisedPlant, loop, omega: np.ndarray) -> np.ndarray:
    """N(jw) with e padded by zero rows to dim(w): shape (len(omega), n_delta + n_w, n_delta + n_w)."""
    response = frequency_response(loop, omega)
    pad = np.zeros((len(omega), plant.n_w - plant.n_e, response.shape[2]), complex)
    return np.concatenate([response, pad], axis=1)


def analyse(plant: GeneralisedPlant, controller, omega: np.ndarray = OMEGA, mixed_bound: bool = True) -> MuAnalysis:
    """All-complex (and, with mixed_bound, mixed) mu upper bounds of F_l(P, K) over omega, with the complex
    bound's D scales. ab13md takes 20-60 ms a call here, so the D-K iterations skip the mixed bound."""
    loop = lower_lft(plant.system, controller, plant.n_y, plant.n_u)
    response = padded_response(plant, loop, omega)
    n_blocks = plant.n_delta
    nblock = np.array([1] * n_blocks + [plant.n_w])
    mixed_type = np.array([1 if real else 2 for real in plant.real_blocks] + [2])
    complex_type = np.full(n_blocks + 1, 2)
    mixed, cplx, scales = np.empty(len(omega)), np.empty(len(omega)), np.empty((len(omega), n_blocks))
    for k, z in enumerate(response):
        z = np.asfortranarray(z)
        if mixed_bound:
            mixed[k] = slycot.ab13md(z, nblock, mixed_type)[0]
        bound, d, _, _ = slycot.ab13md(z, nblock, complex_type)
        cplx[k] = bound
        scales[k] = d[:n_blocks] / d[-1]
    # a real bound above the complex one is ab13md's iteration not converging; the complex bound is valid for both
    return MuAnalysis(omega, np.minimum(mixed, cplx) if mixed_bound else None, cplx, scales)


def reference_floor(plant: GeneralisedPlant, omega: np.ndarray = OMEGA) -> np.ndarray:
    """A lower bound of mu per frequency that holds for every controller: with Delta and the other inputs at zero,
    e = P_er r + P_eu u, and a 2-DOF controller can at best choose u / r at each frequency, so
    mu >= sigma_max(N_ew) >= |N_er| >= min_q |P_er + P_eu q| (least squares over the complex q)."""
    response = frequency_response(plant.system, omega)
    rows = slice(plant.n_delta, plant.n_delta + plant.n_e)
    floor = np.empty(len(omega))
    for k, p in enumerate(response):
        p_er, p_eu = p[rows, plant.n_delta], p[rows, -plant.n_u:]
        q = np.linalg.lstsq(p_eu, p_er, rcond=None)[0]
        floor[k] = np.linalg.norm(p_er - p_eu @ q)
    return floor
