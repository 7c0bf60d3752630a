"""Normalised (left) coprime factor balanced reduction of a controller: truncation, the method of MATLAB's ncfmr
and of the thesis (seed line 3002), or residualisation (singular perturbation) of the same balanced factors.

K = M^-1 N with [N M] stable and normalised; [N M] is balanced and reduced, K_r = M_r^-1 N_r. The factors'
Hankel singular values are all below 1 and say how much each state matters. Works for unstable K.
"""

import control as ct
import numpy as np
from scipy.linalg import cholesky, solve_continuous_are, solve_continuous_lyapunov, svd

from flightstack.control.mu_design.lti import matrices

#: Hankel singular values below this fraction of the largest are numerically zero: their states are dropped.
MIN_RELATIVE_HSV = 1e-12


def left_coprime_factors(sys) -> tuple[ct.StateSpace, int]:
    """[N M] of the normalised left coprime factorisation of sys, and sys's input count."""
    a, b, c, d = matrices(sys)
    p, m = c.shape[0], b.shape[1]
    r = np.eye(p) + d @ d.T
    s = np.eye(m) + d.T @ d
    r_inv = np.linalg.inv(r)
    a_r = a - b @ np.linalg.solve(s, d.T @ c)
    # filter ARE: a_r Z + Z a_r^T - Z C^T R^-1 C Z + B S^-1 B^T = 0
    z = solve_continuous_are(a_r.T, c.T, b @ np.linalg.solve(s, b.T), r)
    h = -(b @ d.T + z @ c.T) @ r_inv
    r_half = np.linalg.inv(cholesky(r, lower=True))
    a_f = a + h @ c
    b_f = np.hstack([b + h @ d, h])
    c_f = r_half @ c
    d_f = r_half @ np.hstack([d, np.eye(p)])
    return ct.ss(a_f, b_f, c_f, d_f), m


def _balancing(sys, kept: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Square-root balancing of a stable sys: the projections (left, right), n x kept, onto its first `kept`
    balanced states (default: those of nonzero Hankel singular value), and all n Hankel singular values;
    left^T right = I, and the balanced system is (left^T a right, left^T b, c right, d)."""
    a, b, c, _ = matrices(sys)
    wc = solve_continuous_lyapunov(a, -b @ b.T)
    wo = solve_continuous_lyapunov(a.T, -c.T @ c)
    lc = _psd_factor(wc)
    lo = _psd_factor(wo)
    u, hsv, vt = svd(lo.T @ lc)
    if kept is None:
        kept = int(np.count_nonzero(hsv > hsv[0] * MIN_RELATIVE_HSV))
    scale = 1.0 / np.sqrt(hsv[:kept])
    return (lo @ u[:, :kept]) * scale, (lc @ vt[:kept].T) * scale, hsv


def balanced_truncation(sys, order: int) -> tuple[ct.StateSpace, np.ndarray]:
    """Square-root balanced truncation of a stable sys to `order` states, and its Hankel singular values."""
    a, b, c, d = matrices(sys)
    left, right, hsv = _balancing(sys, order)
    return ct.ss(left.T @ a @ right, left.T @ b, c @ right, d), hsv


def balanced_residualisation(sys, order: int) -> tuple[ct.StateSpace, np.ndarray]:
    """Balanced singular perturbation of a stable sys to `order` states: the discarded balanced states are set
    to their steady state, which keeps the DC gain (truncation keeps the high-frequency gain). States of zero
    Hankel singular value (MIN_RELATIVE_HSV) are truncated first."""
    a, b, c, d = matrices(sys)
    left, right, hsv = _balancing(sys)
    a_b, b_b, c_b = left.T @ a @ right, left.T @ b, c @ right
    r = order
    if r >= a_b.shape[0]:
        return ct.ss(a_b, b_b, c_b, d), hsv
    fast_a = np.linalg.solve(a_b[r:, r:], a_b[r:, :r])
    fast_b = np.linalg.solve(a_b[r:, r:], b_b[r:])
    return ct.ss(a_b[:r, :r] - a_b[:r, r:] @ fast_a, b_b[:r] - a_b[:r, r:] @ fast_b,
                 c_b[:, :r] - c_b[:, r:] @ fast_a, d - c_b[:, r:] @ fast_b), hsv


def _psd_factor(gramian: np.ndarray) -> np.ndarray:
    """L with L L^T = gramian, negative round-off eigenvalues clipped to 0."""
    w, v = np.linalg.eigh(0.5 * (gramian + gramian.T))
    return v * np.sqrt(np.clip(w, 0.0, None))


def ncf_reduce(controller, order: int, method: str = "truncate") -> tuple[ct.StateSpace, np.ndarray]:
    """The order-`order` controller M_r^-1 N_r, [N M] reduced by balanced truncation (method 'truncate', the
    thesis's) or balanced residualisation ('residualise'), and the Hankel singular values of [N M]."""
    factors, m = left_coprime_factors(controller)
    reduced, hsv = REDUCTIONS[method](factors, order)
    a, b, c, d = matrices(reduced)
    b_n, b_m, d_n, d_m = b[:, :m], b[:, m:], d[:, :m], d[:, m:]
    d_m_inv = np.linalg.inv(d_m)
    return ct.ss(a - b_m @ d_m_inv @ c, b_n - b_m @ d_m_inv @ d_n, d_m_inv @ c, d_m_inv @ d_n), hsv


REDUCTIONS = {"truncate": balanced_truncation, "residualise": balanced_residualisation}
