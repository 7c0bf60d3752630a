"""The maximum-likelihood pose: the reference the methods of 3.5.2 are judged against.

The pose (position t of the CoG in K_E, m; rotation R, body FLU -> K_E) minimising the reprojection error
of every reading, sum_(m, s) |pi_s(t + R b_m) - (u, v)_ms|^2 / sigma_ms^2, over all units s and markers m:
the likelihood of gaussian window-centre errors of standard deviation sigma (px), by default proportional to
the square root of the window's area A (px^2), the premise of (3.15). Solved by scipy.optimize.least_squares
(Levenberg-Marquardt) over t and a rotation vector relative to a starting pose, with the analytic Jacobian.
"""

import numpy as np
from scipy.optimize import least_squares

from positioning.marker import Rig
from positioning.pose import Layout, Pose, quaternion_from_matrix, rotation_matrix


def _rotvec_matrix(w: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation matrix of a rotation vector w (rad)."""
    angle = np.sqrt(w @ w)
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if angle < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + np.sin(angle) / angle * k + (1.0 - np.cos(angle)) / angle**2 * k @ k


def fit_ml(rig: Rig, uv: np.ndarray, area: np.ndarray, layout: Layout, start: Pose,
           sigma_px: np.ndarray | None = None) -> Pose:
    """The pose minimising the weighted reprojection error of the readings uv (N, S, 2) px, area (N, S) px^2
    (NaN where missing), from `start` (e.g. estimate_pose's). sigma_px (N, S): the window centres' standard
    deviations (px) if the units' noise is known; by default sqrt(area) (variance proportional to area).
    Needs three readings or more (six residuals for six unknowns)."""
    mi, si = np.nonzero(~np.isnan(uv[..., 0]))
    meas = uv[mi, si]
    scale = 1.0 / (np.sqrt(area) if sigma_px is None else np.asarray(sigma_px))[mi, si][:, None]
    M, p4 = rig.P[si, :, :3], rig.P[si, :, 3]
    body = layout.body[mi]
    R0 = rotation_matrix(start.quaternion)

    def project(x):
        R = R0 @ _rotvec_matrix(x[3:])
        world = x[:3] + body @ R.T
        h = (M @ world[:, :, None])[:, :, 0] + p4
        return R, h

    def residuals(x):
        h = project(x)[1]
        return ((h[:, :2] / h[:, 2:3] - meas) * scale).reshape(-1)

    bskew = np.zeros((len(body), 3, 3))  # [b x]
    bskew[:, 0, 1], bskew[:, 0, 2], bskew[:, 1, 2] = -body[:, 2], body[:, 1], -body[:, 0]
    bskew[:, 1, 0], bskew[:, 2, 0], bskew[:, 2, 1] = body[:, 2], -body[:, 1], body[:, 0]

    def jacobian(x):
        R, h = project(x)
        duv = (M[:, :2, :] - (h[:, :2] / h[:, 2:3])[:, :, None] * M[:, 2:3, :]) / h[:, 2:3, None]  # (k, 2, 3)
        # dX/dw = -R [b x] (exact at w = 0, the right Jacobian of SO(3) taken as I: the minimiser is unchanged)
        J = np.concatenate([duv, -duv @ R @ bskew], axis=2) * scale[:, :, None]
        return J.reshape(-1, 6)

    fit = least_squares(residuals, np.concatenate([start.position, np.zeros(3)]), jac=jacobian, method="lm",
                        xtol=1e-12, ftol=1e-12)
    R = R0 @ _rotvec_matrix(fit.x[3:])
    return Pose(fit.x[:3], quaternion_from_matrix(R), fit.x[:3] + layout.body @ R.T)
