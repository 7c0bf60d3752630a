"""Fitted D scales of the D-K iteration: stable, minimum-phase rational d_i(s) through ab13md's |d_i(jw)|.

Each d_i(s) = c prod(s / z_j + 1) / prod(s / p_j + 1), poles and zeros real, inside the analysis grid, the fit
in log magnitude weighted by (mu(w) / max mu)^4 so that it is good near the peak.
"""

import control as ct
import numpy as np
from scipy.optimize import least_squares

from flightstack.control.mu_design.lti import frequency_response, lower_lft
from flightstack.control.mu_design.mu_analysis import MuAnalysis
from flightstack.control.mu_design.plants import GeneralisedPlant

MAX_ORDER = 4  # the thesis's maximum D order (seed lines 2979-2981)
PEAK_TOLERANCE = 0.03


def _log_magnitude(params: np.ndarray, omega: np.ndarray, order: int) -> np.ndarray:
    zeros, poles = 10.0 ** params[1:1 + order], 10.0 ** params[1 + order:]
    value = np.full(omega.shape, params[0])
    for z, p in zip(zeros, poles):
        value += 0.5 * (np.log(1.0 + (omega / z) ** 2) - np.log(1.0 + (omega / p) ** 2))
    return value


def fit_scale(omega: np.ndarray, magnitude: np.ndarray, weight: np.ndarray, order: int) -> ct.TransferFunction:
    """The order-`order` d(s) whose log |d(jw)| fits log magnitude in weighted least squares."""
    target = np.log(magnitude)
    start = np.concatenate([[np.average(target, weights=weight)],
                            np.linspace(-2.0, 2.0, order) + 0.1, np.linspace(-2.0, 2.0, order) - 0.1])
    lo, hi = np.log10(omega[0]), np.log10(omega[-1])
    bounds = (np.concatenate([[-np.inf], np.full(2 * order, lo)]), np.concatenate([[np.inf], np.full(2 * order, hi)]))
    sqrt_w = np.sqrt(weight)
    fit = least_squares(lambda q: sqrt_w * (_log_magnitude(q, omega, order) - target), start, bounds=bounds)
    q = fit.x
    num, den = np.array([np.exp(q[0])]), np.array([1.0])
    for z, p in zip(10.0 ** q[1:1 + order], 10.0 ** q[1 + order:]):
        num, den = np.polymul(num, [1.0 / z, 1.0]), np.polymul(den, [1.0 / p, 1.0])
    return ct.tf(num, den)


def scaled_peak(plant: GeneralisedPlant, controller, scales: list[ct.TransferFunction], omega: np.ndarray) -> float:
    """max over omega of sigma_max(D N D^-1), D = diag(|d_i(jw)|, I)."""
    loop = lower_lft(plant.system, controller, plant.n_y, plant.n_u)
    response = frequency_response(loop, omega)
    peak = 0.0
    for k, w in enumerate(omega):
        d = np.ones(response.shape[2])
        d[:plant.n_delta] = [abs(complex(s(1j * w))) for s in scales]
        row = np.concatenate([d[:plant.n_delta], np.ones(response.shape[1] - plant.n_delta)])
        peak = max(peak, np.linalg.svd(row[:, None] * response[k] / d[None, :], compute_uv=False)[0])
    return float(peak)


def fit_scales(plant: GeneralisedPlant, controller, analysis: MuAnalysis) -> list[ct.TransferFunction]:
    """One d_i(s) per uncertainty block, all of the lowest order whose scaled peak is within 3 % of the best."""
    weight = (analysis.complex / analysis.complex.max()) ** 4
    candidates, peaks = [], []
    for order in range(MAX_ORDER + 1):
        fits = [fit_scale(analysis.omega, analysis.scales[:, i], weight, order) for i in range(plant.n_delta)]
        candidates.append(fits)
        peaks.append(scaled_peak(plant, controller, fits, analysis.omega))
    best = min(peaks)
    return next(fits for fits, peak in zip(candidates, peaks) if peak <= best * (1.0 + PEAK_TOLERANCE))


def scaled_plant(plant: GeneralisedPlant, scales: list[ct.TransferFunction]) -> ct.StateSpace:
    """D_l P D_r with D_l = diag(d_i(s), I) on the outputs and D_r = diag(1 / d_i(s), I) on the inputs."""
    n_out_rest = plant.n_e + plant.n_y
    n_in_rest = plant.n_w + plant.n_u
    left = ct.append(*[ct.ss(s) for s in scales], ct.ss([], [], [], np.eye(n_out_rest)))
    right = ct.append(*[ct.ss(1 / s) for s in scales], ct.ss([], [], [], np.eye(n_in_rest)))
    return ct.ss(left * plant.system * right)
