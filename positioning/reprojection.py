"""A vehicle's readings against a pose: the weighted reprojection residuals, the normal matrix of the pose,
each reading's outlier test, and the pose's covariance from its normal matrix.

A reading is unit s's window centre uv (px) of marker m with its area (px^2); its weight is 1 / area (the
premise of (3.15): a window centre's variance grows with the window's area). At the pose (CoG position, m,
and rotation body -> K_E) a reading's weighted residual is r = sqrt(w) (proj - uv) (2,) and its weighted
Jacobian J (2 x 6) the derivative of sqrt(w) proj with respect to the CoG position and a rotation vector in
K_E. The normal matrix N = sum J^T J; the residual sum of squares sum |r|^2 has 2k - 6 degrees of freedom
for k readings.

Outlier test (Baarda's w-test for a 2D observation): at the least-squares pose a reading's residual has the
covariance s^2 Q, Q = I - J N^-1 J^T (s^2 the variance factor, px^2 per px^2 of area), so
T = r^T Q^-1 r / s^2 is chi-square with 2 degrees of freedom. `reprojection` gives r^T Q^-1 r; a reading
the other readings fix completely (Q singular: nothing to test it against) gets 0.

Arrays: uv (N, S, 2) px for N markers and S units, area (N, S) px^2, NaN where unit s does not see marker m.
"""

from typing import NamedTuple

import numpy as np
from numba import njit

from frames.rotations import body_to_rates
from positioning.marker import Rig
from positioning.pose import Layout


class Reprojection(NamedTuple):
    """A vehicle's readings at a pose."""

    normal: np.ndarray  # (6, 6) N for (CoG position, K_E rotation vector)
    residual: float  # the weighted residual sum of squares, px^2 / px^2
    dof: int  # its degrees of freedom, 2k - 6
    tests: np.ndarray  # (N, S) r^T Q^-1 r per reading, px^2 / px^2; NaN where missing (all NaN if N is singular)
    worst: tuple[int, int]  # (marker, unit) of the largest test


def reprojection(rig: Rig, uv: np.ndarray, area: np.ndarray, layout: Layout, position: np.ndarray,
                 rotation: np.ndarray) -> Reprojection:
    """The readings uv, area at the pose (position m, rotation body -> K_E)."""
    normal, residual, k, tests, m, s = _reprojection(rig.P, *(np.ascontiguousarray(a, dtype=float) for a in (
        uv, area, position, rotation)), layout.body)
    return Reprojection(normal, residual, 2 * k - 6, tests, (m, s))


@njit(cache=True)
def _weighted_reading(P, uv, area, X, arm, J):
    """A reading's weighted residual (u, v) at its marker's position X (m, K_E; arm = R b); its weighted
    Jacobian into J (2, 6)."""
    h0 = P[0, 3] + P[0, 0] * X[0] + P[0, 1] * X[1] + P[0, 2] * X[2]
    h1 = P[1, 3] + P[1, 0] * X[0] + P[1, 1] * X[1] + P[1, 2] * X[2]
    h2 = P[2, 3] + P[2, 0] * X[0] + P[2, 1] * X[1] + P[2, 2] * X[2]
    root = np.sqrt(1.0 / area)
    for r, proj in ((0, h0 / h2), (1, h1 / h2)):
        d0 = (P[r, 0] - proj * P[2, 0]) / h2 * root  # d(u or v)/dX, weighted
        d1 = (P[r, 1] - proj * P[2, 1]) / h2 * root
        d2 = (P[r, 2] - proj * P[2, 2]) / h2 * root
        J[r, 0], J[r, 1], J[r, 2] = d0, d1, d2
        # dX/dw = -[R b x], so d(u or v)/dw = -duv [R b x] = R b x duv
        J[r, 3] = arm[1] * d2 - arm[2] * d1
        J[r, 4] = arm[2] * d0 - arm[0] * d2
        J[r, 5] = arm[0] * d1 - arm[1] * d0
    return (h0 / h2 - uv[0]) * root, (h1 / h2 - uv[1]) * root


@njit(cache=True)
def _marker_point(rotation, marker, position, arm, X):
    """arm = R marker (the marker's offset in K_E, m) and X = position + arm (the marker in K_E, m), in place."""
    for c in range(3):
        arm[c] = rotation[c, 0] * marker[0] + rotation[c, 1] * marker[1] + rotation[c, 2] * marker[2]
        X[c] = position[c] + arm[c]


@njit(cache=True)
def _reprojection(P, uv, area, position, rotation, body):
    normal = np.zeros((6, 6))
    residual, k = normal_matrix(P, uv, area, position, rotation, body, normal)
    tests = np.full(area.shape, np.nan)
    if not np.all(np.isfinite(normal)) or abs(np.linalg.det(normal)) < 1e-300:
        return normal, residual, k, tests, 0, 0
    worst_m, worst_s = reading_tests(P, uv, area, position, rotation, body, np.linalg.inv(normal), tests)
    return normal, residual, k, tests, worst_m, worst_s


@njit(cache=True)
def normal_matrix(P, uv, area, position, rotation, body, normal):
    """The readings' normal matrix N added into normal (6, 6) (zeros on entry): (residual sum of squares,
    readings k)."""
    n_markers, n_units = area.shape
    residual, k = 0.0, 0
    J = np.empty((2, 6))
    X, arm = np.empty(3), np.empty(3)
    for m in range(n_markers):
        _marker_point(rotation, body[m], position, arm, X)
        for s in range(n_units):
            if np.isnan(uv[m, s, 0]):
                continue
            k += 1
            ru, rv = _weighted_reading(P[s], uv[m, s], area[m, s], X, arm, J)
            residual += ru * ru + rv * rv
            for i in range(6):
                for j in range(6):
                    normal[i, j] += J[0, i] * J[0, j] + J[1, i] * J[1, j]
    return residual, k


@njit(cache=True)
def reading_tests(P, uv, area, position, rotation, body, inverse, tests):
    """Each reading's r^T Q^-1 r into tests (N, S) (NaN where missing, untouched) from N^-1 (6, 6): the
    (marker, unit) of the largest."""
    n_markers, n_units = area.shape
    worst_m, worst_s, worst = 0, 0, -1.0
    J, A = np.empty((2, 6)), np.empty((2, 6))
    X, arm = np.empty(3), np.empty(3)
    for m in range(n_markers):
        _marker_point(rotation, body[m], position, arm, X)
        for s in range(n_units):
            if np.isnan(uv[m, s, 0]):
                continue
            ru, rv = _weighted_reading(P[s], uv[m, s], area[m, s], X, arm, J)
            for r in range(2):
                for j in range(6):
                    A[r, j] = J[r, 0] * inverse[0, j] + J[r, 1] * inverse[1, j] + J[r, 2] * inverse[2, j] \
                        + J[r, 3] * inverse[3, j] + J[r, 4] * inverse[4, j] + J[r, 5] * inverse[5, j]
            q00, q01, q11 = 1.0, 0.0, 1.0  # Q = I - J N^-1 J^T
            for j in range(6):
                q00 -= A[0, j] * J[0, j]
                q01 -= A[0, j] * J[1, j]
                q11 -= A[1, j] * J[1, j]
            det = q00 * q11 - q01 * q01
            test = (q11 * ru * ru - 2.0 * q01 * ru * rv + q00 * rv * rv) / det if det > 1e-9 else 0.0
            tests[m, s] = test
            if not test <= worst:  # NaN wins: it fails every test
                worst_m, worst_s, worst = m, s, test
    return worst_m, worst_s


@njit(cache=True)
def euler_jacobian(attitude: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """(6, 6) d(x, y, z, roll, pitch, yaw) / d(x, y, z, w) for a K_E rotation vector w: R_r^-1 R^T (2.4)."""
    G = np.eye(6)
    G[3:, 3:] = body_to_rates(attitude[0], attitude[1]) @ rotation.T.copy()
    return G


@njit(cache=True)
def euler_covariance(normal: np.ndarray, s2: float, attitude: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """(6, 6) covariance of (x, y, z, roll, pitch, yaw): G (s2 normal^-1) G^T, G the euler_jacobian."""
    G = euler_jacobian(attitude, rotation)
    return G @ (s2 * np.linalg.inv(normal)) @ G.T
