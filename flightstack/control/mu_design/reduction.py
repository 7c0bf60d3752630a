"""Normalised (left) coprime factor balanced truncation of a controller, the method of MATLAB's ncfmr.

K = M^-1 N with [N M] stable and normalised; [N M] is balanced and truncated, K_r = M_r^-1 N_r. The factors'
Hankel singular values are all below 1 and say how much each state matters. Works for unstable K.
"""

import control as ct
import numpy as np
from scipy.linalg import cholesky, solve_continuous_are, solve_continuous_lyapunov, svd

from flightstack.control.mu_design.lti import matrices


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


def balanced_truncation(sys, order: int) -> tuple[ct.StateSpace, np.ndarray]:
    """Square-root balanced truncation of a stable sys to `order` states, and its Hankel singular values."""
    a, b, c, d = matrices(sys)
    wc = solve_continuous_lyapunov(a, -b @ b.T)
    wo = solve_continuous_lyapunov(a.T, -c.T @ c)
    lc = _psd_factor(wc)
    lo = _psd_factor(wo)
    u, hsv, vt = svd(lo.T @ lc)
    scale = 1.0 / np.sqrt(hsv[:order])
    left = (lo @ u[:, :order]) * scale  # n x r
    right = (lc @ vt[:order].T) * scale  # n x r
    return ct.ss(left.T @ a @ right, left.T @ b, c @ right, d), hsv


def _psd_factor(gramian: np.ndarray) -> np.ndarray:
    """L with L L^T = gramian, negative round-off eigenvalues clipped to 0."""
    w, v = np.linalg.eigh(0.5 * (gramian + gramian.T))
    return v * np.sqrt(np.clip(w, 0.0, None))


def ncf_reduce(controller, order: int) -> tuple[ct.StateSpace, np.ndarray]:
    """The order-`order` controller M_r^-1 N_r, and the Hankel singular values of [N M]."""
    factors, m = left_coprime_factors(controller)
    reduced, hsv = balanced_truncation(factors, order)
    a, b, c, d = matrices(reduced)
    b_n, b_m, d_n, d_m = b[:, :m], b[:, m:], d[:, :m], d[:, m:]
    d_m_inv = np.linalg.inv(d_m)
    return ct.ss(a - b_m @ d_m_inv @ c, b_n - b_m @ d_m_inv @ d_n, d_m_inv @ c, d_m_inv @ d_n), hsv
