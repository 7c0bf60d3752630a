"""A vehicle's readings against a pose: the weighted reprojection residuals, the normal matrix of the pose and
each reading's outlier test.

A reading is unit s's window centre uv (px) of marker m with its area (px^2); its weight is 1 / area (the
premise of (3.15): a window centre's variance grows with the window's area). At the pose (CoG position, m,
and rotation body -> K_E) a reading's weighted residual is r = sqrt(w) (proj - uv) (2,) and its weighted
Jacobian J (2 x 6) the derivative of sqrt(w) proj with respect to the CoG position and a rotation vector in
K_E. The normal matrix N = sum J^T J; the residual sum of squares sum |r|^2 has 2k - 6 degrees of freedom
for k readings.

Outlier test (Baarda's w-test for a 2D observation): at the least-squares pose a reading's residual has the
covariance s^2 Q, Q = I - J N^-1 J^T (s^2 the variance factor, px^2 per px^2 of area), so
T = r^T Q^-1 r / s^2 is chi-square with 2 degrees of freedom. `reading_tests` returns r^T Q^-1 r; a reading
the other readings fix completely (Q singular: nothing to test it against) gets 0.

Arrays: uv (N, S, 2) px for N markers and S units, area (N, S) px^2, NaN where unit s does not see marker m.
"""

import numpy as np
from numba import njit

from positioning.marker import Rig
from positioning.pose import Layout


def pose_covariance(rig: Rig, uv: np.ndarray, area: np.ndarray, layout: Layout, position: np.ndarray,
                    rotation: np.ndarray) -> tuple[np.ndarray, float, int]:
    """The normal matrix N (6, 6) of the readings at the pose (position m, rotation body -> K_E) for
    (position, K_E rotation vector); the weighted residual sum of squares (px^2 / px^2) and its degrees of
    freedom 2k - 6."""
    normal, residual, k = _normal_matrix(rig.P, *_contiguous(uv, area, position, rotation), layout.body)
    return normal, residual, 2 * k - 6


def reading_tests(rig: Rig, uv: np.ndarray, area: np.ndarray, layout: Layout, position: np.ndarray,
                  rotation: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(N, S) r^T Q^-1 r of every reading (px^2 / px^2; NaN where missing) at the pose, N its normal matrix
    (pose_covariance's)."""
    return _reading_tests(rig.P, *_contiguous(uv, area, position, rotation), layout.body, np.linalg.inv(normal))


def _contiguous(uv, area, position, rotation):
    return tuple(np.ascontiguousarray(a, dtype=float) for a in (uv, area, position, rotation))


@njit(cache=True)
def _weighted_reading(P, uv, area, X, arm, J):
    """A reading's weighted residual (2,) at its marker's position X (m, K_E, arm = R b); its weighted Jacobian
    into J (2, 6)."""
    M = P[:, :3]
    h = P[:, 3].copy()
    for c in range(3):
        h += M[:, c] * X[c]
    proj = np.array([h[0] / h[2], h[1] / h[2]])
    root = np.sqrt(1.0 / area)
    for r in range(2):
        duv = (M[r] - proj[r] * M[2]) / h[2]  # d(u or v)/dX
        J[r, :3] = duv * root
        # dX/dw = -[R b x], so d(u or v)/dw = -duv [R b x] = R b x duv
        J[r, 3] = (arm[1] * duv[2] - arm[2] * duv[1]) * root
        J[r, 4] = (arm[2] * duv[0] - arm[0] * duv[2]) * root
        J[r, 5] = (arm[0] * duv[1] - arm[1] * duv[0]) * root
    return (proj - uv) * root


@njit(cache=True)
def _normal_matrix(P, uv, area, position, rotation, body):
    normal, residual, k = np.zeros((6, 6)), 0.0, 0
    J = np.empty((2, 6))
    for m in range(uv.shape[0]):
        arm = rotation @ body[m]
        for s in range(uv.shape[1]):
            if np.isnan(uv[m, s, 0]):
                continue
            k += 1
            r = _weighted_reading(P[s], uv[m, s], area[m, s], position + arm, arm, J)
            residual += r @ r
            normal += J.T @ J
    return normal, residual, k


@njit(cache=True)
def _reading_tests(P, uv, area, position, rotation, body, normal_inv):
    tests = np.full(area.shape, np.nan)
    J = np.empty((2, 6))
    for m in range(uv.shape[0]):
        arm = rotation @ body[m]
        for s in range(uv.shape[1]):
            if np.isnan(uv[m, s, 0]):
                continue
            r = _weighted_reading(P[s], uv[m, s], area[m, s], position + arm, arm, J)
            Q = np.eye(2) - J @ normal_inv @ J.T
            det = Q[0, 0] * Q[1, 1] - Q[0, 1] * Q[1, 0]
            if det <= 1e-9:
                tests[m, s] = 0.0
                continue
            tests[m, s] = (Q[1, 1] * r[0] ** 2 - 2.0 * Q[0, 1] * r[0] * r[1] + Q[0, 0] * r[1] ** 2) / det
    return tests
