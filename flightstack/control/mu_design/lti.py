"""State-space operations the design needs, written out so that their conventions are explicit.

Systems are `control.StateSpace` in continuous time unless a `dt` is given. Feedback follows SLICOT:
u = K y (positive), F_l(P, K) closes P's last n_u inputs and last n_y outputs.
"""

import control as ct
import numpy as np


def matrices(sys) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return (np.asarray(sys.A, float), np.asarray(sys.B, float), np.asarray(sys.C, float), np.asarray(sys.D, float))


def lower_lft(plant, controller, n_y: int, n_u: int) -> ct.StateSpace:
    """F_l(P, K): P's last n_y outputs feed K, K's outputs drive P's last n_u inputs (u = K y)."""
    a, b, c, d = matrices(plant)
    ak, bk, ck, dk = matrices(controller)
    b1, b2 = b[:, :-n_u], b[:, -n_u:]
    c1, c2 = c[:-n_y], c[-n_y:]
    d11, d12, d21, d22 = d[:-n_y, :-n_u], d[:-n_y, -n_u:], d[-n_y:, :-n_u], d[-n_y:, -n_u:]
    # u = ck xk + dk y, y = c2 x + d21 w + d22 u  ->  u = L (dk c2 x + ck xk + dk d21 w), L = (I - dk d22)^-1
    inv = np.linalg.inv(np.eye(n_u) - dk @ d22)
    u_x, u_xk, u_w = inv @ dk @ c2, inv @ ck, inv @ dk @ d21
    y_x, y_xk, y_w = c2 + d22 @ u_x, d22 @ u_xk, d21 + d22 @ u_w
    a_cl = np.block([[a + b2 @ u_x, b2 @ u_xk], [bk @ y_x, ak + bk @ y_xk]])
    b_cl = np.vstack([b1 + b2 @ u_w, bk @ y_w])
    c_cl = np.hstack([c1 + d12 @ u_x, d12 @ u_xk])
    d_cl = d11 + d12 @ u_w
    return ct.ss(a_cl, b_cl, c_cl, d_cl, plant.dt)


def upper_lft_static(plant, delta: np.ndarray) -> ct.StateSpace:
    """F_u(P, Delta) for a constant Delta (n_delta x n_delta): w_Delta = Delta z_Delta on P's first channels."""
    n = delta.shape[0]
    a, b, c, d = matrices(plant)
    inv = np.linalg.inv(np.eye(n) - delta @ d[:n, :n])
    # w_Delta = inv delta (c1 x + d12 w)
    gain_x, gain_w = inv @ delta @ c[:n], inv @ delta @ d[:n, n:]
    a_p = a + b[:, :n] @ gain_x
    b_p = b[:, n:] + b[:, :n] @ gain_w
    c_p = c[n:] + d[n:, :n] @ gain_x
    d_p = d[n:, n:] + d[n:, :n] @ gain_w
    return ct.ss(a_p, b_p, c_p, d_p, plant.dt)


def frequency_response(sys, omega: np.ndarray) -> np.ndarray:
    """C (jw I - A)^-1 B + D at each omega (rad/s), shape (len(omega), outputs, inputs); continuous systems."""
    a, b, c, d = matrices(sys)
    eye = np.eye(a.shape[0])
    return np.array([c @ np.linalg.solve(1j * w * eye - a, b) + d for w in omega])


def spectral_abscissa(sys) -> float:
    """Largest real part of the poles (continuous: < 0 is stable)."""
    eig = np.linalg.eigvals(matrices(sys)[0])
    return float(eig.real.max()) if eig.size else -np.inf


def spectral_radius(sys) -> float:
    """Largest pole magnitude (discrete: < 1 is stable)."""
    eig = np.linalg.eigvals(matrices(sys)[0])
    return float(np.abs(eig).max()) if eig.size else 0.0


def hinf_norm(sys) -> float:
    """||sys||_inf of a stable continuous system (ab13dd through control.linfnorm)."""
    return float(ct.linfnorm(sys)[0])
