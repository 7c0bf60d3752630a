"""The K-step: H-infinity synthesis by gamma bisection on SLICOT sb10fd, every candidate validated.

sb10fd returns controllers below the optimal gamma whose closed loops exceed it, and control.hinfsyn (sb10ad)
refuses these plants or misreports gamma. So the plant's states are balanced first (tb01id), and a gamma is
accepted only if sb10fd succeeds, F_l(P, K) is stable and its own H-infinity norm is <= gamma (1 + 1e-3).
"""

from dataclasses import dataclass

import control as ct
import numpy as np
import slycot

from flightstack.control.mu_design.lti import hinf_norm, lower_lft, matrices, spectral_abscissa

NORM_SLACK = 1e-3


@dataclass(frozen=True)
class HinfResult:
    controller: ct.StateSpace
    gamma: float  # ||F_l(P, K)||_inf, computed here


def balanced(sys) -> ct.StateSpace:
    """sys with its state coordinates balanced by tb01id (job 'A'); the transfer function is unchanged."""
    a, b, c, d = matrices(sys)
    n, m, p = a.shape[0], b.shape[1], c.shape[0]
    _, a_bal, b_bal, c_bal, _ = slycot.tb01id(n, m, p, 0.0, a.copy(), b.copy(), c.copy(), job="A")
    return ct.ss(a_bal, b_bal, c_bal, d)


def _attempt(a, b, c, d, n_y, n_u, gamma, plant) -> HinfResult | None:
    n, m, p = a.shape[0], b.shape[1], c.shape[0]
    try:
        ak, bk, ck, dk, _ = slycot.sb10fd(n, m, p, n_u, n_y, gamma, a, b, c, d)
    except (ArithmeticError, ValueError):
        return None
    controller = ct.ss(ak, bk, ck, dk)
    loop = lower_lft(plant, controller, n_y, n_u)
    if spectral_abscissa(loop) >= 0.0:
        return None
    norm = hinf_norm(loop)
    if not np.isfinite(norm) or norm > gamma * (1.0 + NORM_SLACK):
        return None
    return HinfResult(controller, norm)


def hinf_synthesis(plant, n_y: int, n_u: int, gamma_max: float = 1e4, rtol: float = 2e-3) -> HinfResult:
    """The controller of the smallest validated gamma, bisected in log scale to a relative width rtol."""
    plant = balanced(plant)
    a, b, c, d = matrices(plant)
    best, hi = None, 2.0
    while best is None:
        best = _attempt(a, b, c, d, n_y, n_u, hi, plant)
        if best is None:
            hi *= 4.0
            if hi > gamma_max:
                raise RuntimeError(f"no validated H-infinity controller up to gamma {gamma_max}")
    hi = best.gamma
    lo = hi / 64.0
    while hi / lo > 1.0 + rtol:
        mid = np.sqrt(hi * lo)
        result = _attempt(a, b, c, d, n_y, n_u, mid, plant)
        if result is None:
            lo = mid
        else:
            best, hi = result, min(mid, result.gamma)
    return best
