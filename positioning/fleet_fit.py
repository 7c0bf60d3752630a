"""The vehicles of one instant solved in one compiled call: positioning.service's per-vehicle path (the pose by
the penalty method, its reprojection and w-tests, the rejection of outlying readings, the covariance and the
predicted windows) over arrays with one row per vehicle.

The rays and their triangulation are the per-vehicle path's kernels; everything after them is its own, in
explicit loops over preallocated scratch (`scratch`), because numba's BLAS/LAPACK calls cost about a
microsecond each on these 4 to 12 row matrices: the structure step's normal equations per marker, the penalty
step's Gauss-Newton system accumulated pair by pair and solved in place (positioning.small_linalg), the rotation
fit's quaternion by Jacobi rotations, the normal matrix inverted by Cholesky, the covariance and the windows
summed term by term. The per-vehicle path keeps numpy/LAPACK and is the reference: the results agree within
rounding amplified by the pose's conditioning (tests/positioning/test_fleet_fit.py: poses within 1e-8 m,
covariances 1e-8 relative), every decision the same.

Arrays: uv (V, N, S, 2) px, area (V, N, S) px^2 for V vehicles, the layout's N markers and S units, NaN where
unit s did not report marker m; per vehicle, variance (V,) its average variance factor (px^2 per px^2 of area,
NaN before the first pose) and outliers (V,) its inconsistent poses in a row, both updated in place.
Frames: K_E z up, m; bodies FLU; quaternions (w, x, y, z) body -> K_E; angles rad.
"""

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from frames.rotations import body_to_rates, euler_from_quat
from positioning.camera import IMAGE_SIZE_PX
from positioning.marker import Rig, _rays, _solve_rays
from positioning.pose import PENALTY_C, PENALTY_C_MID, Layout, rotation_matrix
from positioning.reprojection import normal_matrix, reading_tests
from positioning.small_linalg import solve_in_place, spd_inverse, top_eigenvector

IMAGE_WIDTH_PX, IMAGE_HEIGHT_PX = IMAGE_SIZE_PX
MAX_MARKERS = 8  # layouts up to this many markers: 2^N subsets tabled
#: A vehicle's outcome at an instant (`status`)
NO_READINGS, POSE, UNRESOLVED, INCONSISTENT = 0, 1, 2, 3


class SubsetTables(NamedTuple):
    """positioning.pose.Subset of every subset of a layout's N markers, row i the subset of the markers whose
    bit is set in i, padded to the largest (T triples, K pairs); an invalid row (no three markers spanning a
    plane) is zeros."""

    valid: np.ndarray  # (2^N,) bool
    n_triples: np.ndarray  # (2^N,) int64
    triples: np.ndarray  # (2^N, T, 3) int64
    abg: np.ndarray  # (2^N, T, 3)
    base: np.ndarray  # (2^N,) int64
    pinv: np.ndarray  # (2^N, 3, N + 1): the subset's (3, n + 1) in its first n + 1 columns
    affine_normal: np.ndarray  # (2^N, 3N, 3N): the subset's (3n, 3n) in its top left
    n_pairs: np.ndarray  # (2^N,) int64
    all_incidence: np.ndarray  # (2^N, K, N)
    all_r0sq: np.ndarray  # (2^N, K)


def subset_tables(layout: Layout) -> SubsetTables:
    """The tables of a layout of at most MAX_MARKERS markers (from its own Layout.subset)."""
    n = len(layout.body)
    if n > MAX_MARKERS:
        raise ValueError(f"{n} markers: at most {MAX_MARKERS} are tabled")
    rows = 1 << n
    subsets = [layout.subset(np.array([(i >> m) & 1 for m in range(n)], bool)) for i in range(rows)]
    t_max = max((len(s.triples) for s in subsets if s is not None), default=0)
    k_max = n * (n - 1) // 2
    t = SubsetTables(np.zeros(rows, np.bool_), np.zeros(rows, np.int64), np.zeros((rows, t_max, 3), np.int64),
                     np.zeros((rows, t_max, 3)), np.zeros(rows, np.int64), np.zeros((rows, 3, n + 1)),
                     np.zeros((rows, 3 * n, 3 * n)), np.zeros(rows, np.int64), np.zeros((rows, k_max, n)),
                     np.zeros((rows, k_max)))
    for i, s in enumerate(subsets):
        if s is None:
            continue
        size, triples, pairs = s.pinv.shape[1] - 1, len(s.triples), len(s.all_r0sq)
        t.valid[i], t.n_triples[i], t.base[i], t.n_pairs[i] = True, triples, s.base, pairs
        t.triples[i, :triples], t.abg[i, :triples] = s.triples, s.abg
        t.pinv[i, :, :size + 1] = s.pinv
        t.affine_normal[i, :3 * size, :3 * size] = s.affine_normal
        t.all_incidence[i, :pairs, :size], t.all_r0sq[i, :pairs] = s.all_incidence, s.all_r0sq
    return t


def scratch(n_markers: int, n_units: int) -> tuple:
    """The fleet call's working arrays for layouts of n_markers markers seen by n_units units, reused by every
    vehicle: the penalty system (A, its right-hand side, the markers x, the fixed part), the structure step's
    H (N, 3, 3), g (N, 3), start (N, 3), ray weights (N, S), the markers kept (N, 3), the rotation fit's M,
    K3 and eigenvectors, and the reprojection's normal inverse (6, 6)."""
    m = 3 * n_markers
    return (np.empty((m, m)), np.empty(m), np.empty(m), np.empty((m, m)), np.empty((n_markers, 3, 3)),
            np.empty((n_markers, 3)), np.empty((n_markers, 3)), np.empty((n_markers, n_units)),
            np.empty((n_markers, 3)), np.empty((3, 3)), np.empty((4, 4)), np.empty((4, 4)), np.empty(4),
            np.empty((6, 6)))


@njit(cache=True)
def _inverse(x: float) -> float:
    """1 / x with numpy's infinity for x = 0 (numba's scalar division raises; the reference divides arrays)."""
    return math.copysign(math.inf, x) if x == 0.0 else 1.0 / x


@njit(cache=True)
def _extract_into(points, n, tables, row, virtual_length, work, position, quaternion):
    """positioning.pose.extract_pose of the first n points (m, K_E) with the subset of tables' row, in loops:
    position (3,) m and quaternion (4,) (w, x, y, z) into the arrays given."""
    M, K, V, eigenvector = work
    triples = tables.n_triples[row]
    o0 = o1 = o2 = n0 = n1 = n2 = 0.0
    for t in range(triples):
        i0, i1, i2 = tables.triples[row, t, 0], tables.triples[row, t, 1], tables.triples[row, t, 2]
        p0, p1, p2 = points[i0, 0], points[i0, 1], points[i0, 2]
        a0, a1, a2 = points[i1, 0] - p0, points[i1, 1] - p1, points[i1, 2] - p2
        b0, b1, b2 = points[i2, 0] - p0, points[i2, 1] - p1, points[i2, 2] - p2
        c0, c1, c2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
        norm = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        if norm == 0.0:  # collinear: NaN, as numpy's division gives in the reference (numba's scalar one raises)
            c0 = c1 = c2 = math.nan
        else:
            c0, c1, c2 = c0 / norm, c1 / norm, c2 / norm
        alpha, beta, gamma = tables.abg[row, t, 0], tables.abg[row, t, 1], tables.abg[row, t, 2]
        o0 += p0 - alpha * a0 - beta * b0 - gamma * c0
        o1 += p1 - alpha * a1 - beta * b1 - gamma * c1
        o2 += p2 - alpha * a2 - beta * b2 - gamma * c2
        if t == tables.base[row]:
            n0, n1, n2 = c0, c1, c2
    position[0], position[1], position[2] = o0 / triples, o1 / triples, o2 / triples
    pinv = tables.pinv[row]
    for i in range(3):  # M = (pinv @ shifted).T, shifted the points and the virtual marker less the origin
        centroid = 0.0
        for k in range(n):
            centroid += points[k, i]
        normal_i = n0 if i == 0 else n1 if i == 1 else n2
        virtual = centroid / n + virtual_length * normal_i - position[i]
        for j in range(3):
            total = 0.0
            for k in range(n):
                total += pinv[j, k] * (points[k, i] - position[i])
            M[i, j] = total + pinv[j, n] * virtual
    # Bar-Itzhack's K3 (positioning.pose._k3) for the order (x, y, z, w)
    K[0, 0] = (M[0, 0] - M[1, 1] - M[2, 2]) / 3.0
    K[1, 1] = (M[1, 1] - M[0, 0] - M[2, 2]) / 3.0
    K[2, 2] = (M[2, 2] - M[0, 0] - M[1, 1]) / 3.0
    K[3, 3] = (M[0, 0] + M[1, 1] + M[2, 2]) / 3.0
    K[0, 1] = K[1, 0] = (M[1, 0] + M[0, 1]) / 3.0
    K[0, 2] = K[2, 0] = (M[2, 0] + M[0, 2]) / 3.0
    K[0, 3] = K[3, 0] = (M[2, 1] - M[1, 2]) / 3.0
    K[1, 2] = K[2, 1] = (M[2, 1] + M[1, 2]) / 3.0
    K[1, 3] = K[3, 1] = (M[0, 2] - M[2, 0]) / 3.0
    K[2, 3] = K[3, 2] = (M[1, 0] - M[0, 1]) / 3.0
    top_eigenvector(K, V, eigenvector)
    sign = 1.0 if eigenvector[3] >= 0 else -1.0
    quaternion[0] = sign * eigenvector[3]
    for i in range(3):
        quaternion[i + 1] = sign * eigenvector[i]


@njit(cache=True)
def _penalty_into(tables, row, n, c, iterations, tol, work):
    """positioning.pose.penalty_markers in loops: Gauss-Newton from x (3n,) on the fixed part F (3n, 3n)
    (H's blocks plus c_mid A^T A) and g (3n,) of the scratch, the normal equations of the pair terms
    accumulated directly into A (pair (a, b): +-8 c d d^T on its four blocks, d = x_a - x_b) and solved in
    place; x holds the markers."""
    A, rhs, x, F, gb = work
    m = 3 * n
    for _ in range(iterations):
        for i in range(m):
            total = gb[i]
            for j in range(m):
                A[i, j] = F[i, j]
                total -= F[i, j] * x[j]
            rhs[i] = total
        p = 0
        for a in range(n):
            for b in range(a + 1, n):
                d0, d1, d2 = x[3 * a] - x[3 * b], x[3 * a + 1] - x[3 * b + 1], x[3 * a + 2] - x[3 * b + 2]
                rho = d0 * d0 + d1 * d1 + d2 * d2 - tables.all_r0sq[row, p]
                p += 1
                for i in range(3):
                    di = d0 if i == 0 else d1 if i == 1 else d2
                    push = 4.0 * c * di * rho
                    rhs[3 * a + i] -= push
                    rhs[3 * b + i] += push
                    for j in range(3):
                        dj = d0 if j == 0 else d1 if j == 1 else d2
                        v = 8.0 * c * di * dj
                        A[3 * a + i, 3 * a + j] += v
                        A[3 * b + i, 3 * b + j] += v
                        A[3 * a + i, 3 * b + j] -= v
                        A[3 * b + i, 3 * a + j] -= v
        solve_in_place(A, rhs, m)
        largest = 0.0
        for i in range(m):
            x[i] += rhs[i]
            largest = max(largest, abs(rhs[i]))
        if largest < tol:
            break


@njit(cache=True)
def _pose(back, centres, uv, area, body, virtual_length, tables, work, position, quaternion) -> bool:
    """positioning.pose.estimate_pose, method "penalty", weighting "distance", in loops over the scratch
    (fleet_fit.scratch): found; position (3,) m and quaternion (4,) into the arrays given."""
    A, rhs, x, F, H, g, start, W, kept, M, K, V, eigenvector, _ = work
    n_markers, n_units = area.shape
    dirs, seen, along, terms = _rays(back, centres, uv)
    points, weights = _solve_rays(dirs, seen, along, terms, area, 2, 1)
    located_row = used_row = n_located = n_used = 0
    for m in range(n_markers):
        rays = 0
        for s in range(n_units):
            rays += seen[m, s]
        if rays >= 2:
            located_row |= 1 << m
            for c in range(3):
                kept[n_located, c] = points[m, c]
            n_located += 1
        if rays >= 1:
            used_row |= 1 << m
            n_used += 1
    if n_located < 3 or not tables.valid[located_row]:
        return False
    extract_work = (M, K, V, eigenvector)
    _extract_into(kept, n_located, tables, located_row, virtual_length, extract_work, position, quaternion)
    rotation = rotation_matrix(quaternion)
    for m in range(n_markers):  # the first pose's markers: the structure step's start
        for c in range(3):
            start[m, c] = position[c] + (rotation[c, 0] * body[m, 0] + rotation[c, 1] * body[m, 1]
                                         + rotation[c, 2] * body[m, 2])
    count, total = 0, 0.0  # the used rays' weights, a lone ray's at the first pose's distance, to mean 1
    for m in range(n_markers):
        lone = not located_row >> m & 1
        for s in range(n_units):
            if not seen[m, s]:
                W[m, s] = 0.0
                continue
            if lone:
                d_pr = dirs[m, s, 0] * start[m, 0] + dirs[m, s, 1] * start[m, 1] + dirs[m, s, 2] * start[m, 2] \
                    - along[m, s]
                W[m, s] = _inverse(area[m, s]) / (d_pr * d_pr)
            else:
                W[m, s] = weights[m, s]
            count += 1
            total += W[m, s]
    scale = count / total
    j = 0
    for m in range(n_markers):  # H, g of (3.13) per used marker; x its start
        if not used_row >> m & 1:
            continue
        H[j], g[j], weight = 0.0, 0.0, 0.0
        for s in range(n_units):
            if seen[m, s]:
                w = W[m, s] * scale
                weight += w
                for i in range(3):
                    for k in range(3):
                        H[j, i, k] -= w * terms[m, s, 3 * i + k]
                    g[j, i] += w * terms[m, s, 9 + i]
        for i in range(3):
            H[j, i, i] += weight
            x[3 * j + i] = start[m, i]
        j += 1
    size = 3 * n_used
    affine = tables.affine_normal[used_row]
    gb = g.reshape(-1)
    for i in range(size):
        for k in range(size):
            F[i, k] = PENALTY_C_MID * affine[i, k]
    for b in range(n_used):
        for i in range(3):
            for k in range(3):
                F[3 * b + i, 3 * b + k] += H[b, i, k]
    _penalty_into(tables, used_row, n_used, PENALTY_C, 10, 1e-6, (A, rhs, x, F, gb))
    found_row = n_found = j = 0
    for m in range(n_markers):
        if not used_row >> m & 1:
            continue
        if not np.isnan(x[3 * j]):
            found_row |= 1 << m
            for c in range(3):
                kept[n_found, c] = x[3 * j + c]
            n_found += 1
        j += 1
    if not tables.valid[found_row]:  # the structure step gave NaN
        return False
    _extract_into(kept, n_found, tables, found_row, virtual_length, extract_work, position, quaternion)
    return True


@njit(cache=True)
def _fit(P, back, centres, uv, area, body, virtual_length, tables, work):
    """positioning.service's _fit, the normal matrix inverted by Cholesky: (found, position, quaternion,
    rotation, N^-1 (6, 6), variance factor, tests (N, S), worst marker, worst unit)."""
    position, quaternion = np.zeros(3), np.zeros(4)
    found = _pose(back, centres, uv, area, body, virtual_length, tables, work, position, quaternion)
    tests = np.full(area.shape, np.nan)
    inverse = np.eye(6)
    if not found or not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion))):
        return False, position, quaternion, np.eye(3), inverse, 0.0, tests, 0, 0
    rotation = rotation_matrix(quaternion)
    normal = work[-1]
    normal[:] = 0.0
    residual, k = normal_matrix(P, uv, area, position, rotation, body, normal)
    if not spd_inverse(normal, inverse):
        return False, position, quaternion, rotation, inverse, 0.0, tests, 0, 0
    worst_m, worst_s = reading_tests(P, uv, area, position, rotation, body, inverse, tests)
    if np.isnan(tests).all():
        return False, position, quaternion, rotation, inverse, 0.0, tests, 0, 0
    return True, position, quaternion, rotation, inverse, residual / (2 * k - 6), tests, worst_m, worst_s


@njit(cache=True)
def _covariance(inverse, s2, attitude, rotation, out):
    """positioning.reprojection.euler_covariance from N^-1 in loops: G (s2 N^-1) G^T (6, 6) into out."""
    G = np.zeros((6, 6))
    rates = body_to_rates(attitude[0], attitude[1])
    for i in range(3):
        G[i, i] = 1.0
        for j in range(3):
            G[3 + i, 3 + j] = rates[i, 0] * rotation[j, 0] + rates[i, 1] * rotation[j, 1] + rates[i, 2] * rotation[j, 2]
    for i in range(6):
        for j in range(6):
            total = 0.0
            for a in range(6):
                row = 0.0
                for b in range(6):
                    row += inverse[a, b] * G[j, b]
                total += G[i, a] * row
            out[i, j] = s2 * total


@njit(cache=True)
def _solvable_without(uv, worst_m, worst_s) -> bool:
    """positioning.service's _solvable_without."""
    seen = ~np.isnan(uv[..., 0])
    seen[worst_m, worst_s] = False
    return (seen.sum(axis=1) >= 2).sum() >= 3 and 2 * seen.sum() > 6


@njit(cache=True)
def _estimate(P, back, centres, uv, area, body, virtual_length, tables, work, average, limits):
    """positioning.service's _estimate up to the covariance (average: NaN for none): (status, rejected, the
    chosen fit's position, quaternion, rotation, N^-1, factor, and its readings uv)."""
    chi2_reading, max_variance_factor, outlier_ratio, max_rejected, rejected_ratio = limits
    known = not np.isnan(average)
    limit = min(max_variance_factor, outlier_ratio * average if known else math.inf)
    has_chosen = has_first = False
    chosen = first = (np.zeros(3), np.zeros(4), np.eye(3), np.eye(6), 0.0)
    chosen_rejected, chosen_uv, first_uv = 0, uv, uv
    for rejected in range(int(max_rejected) + 1):
        ok, position, quaternion, rotation, inverse, s2, tests, worst_m, worst_s = _fit(
            P, back, centres, uv, area, body, virtual_length, tables, work)
        if not ok:
            if rejected == 0:
                return UNRESOLVED, 0, chosen, uv
            break
        fit = (position, quaternion, rotation, inverse, s2)
        outlying = known and not tests[worst_m, worst_s] <= chi2_reading * average
        consistent = s2 <= (limit if rejected == 0 else rejected_ratio * average)
        if consistent and not outlying:
            has_chosen, chosen, chosen_rejected, chosen_uv = True, fit, rejected, uv
            break
        droppable = known and rejected < max_rejected and _solvable_without(uv, worst_m, worst_s)
        if consistent and rejected == 0 and not droppable:
            has_chosen, chosen, chosen_rejected, chosen_uv = True, fit, rejected, uv
            break
        if rejected == 0 and consistent:
            has_first, first, first_uv = True, fit, uv
        if not droppable:
            break
        if rejected == 0:
            uv, area = uv.copy(), area.copy()
        uv[worst_m, worst_s] = np.nan
        area[worst_m, worst_s] = np.nan
    if not has_chosen and has_first:
        has_chosen, chosen, chosen_rejected, chosen_uv = True, first, 0, first_uv
    if not has_chosen:
        return INCONSISTENT, 0, chosen, chosen_uv
    return POSE, chosen_rejected, chosen, chosen_uv


@njit(cache=True)
def _windows(P, body, position, rotation, kept, out):
    """The predicted windows (N, S, 2) px into out: each marker placed at the pose and back-projected (3.5.1)
    into every unit where its reading was not kept and it falls on the panel; NaN elsewhere."""
    width, height = IMAGE_WIDTH_PX, IMAGE_HEIGHT_PX
    for m in range(len(body)):
        X = np.empty(3)
        for c in range(3):
            X[c] = position[c] + (body[m, 0] * rotation[c, 0] + body[m, 1] * rotation[c, 1]
                                  + body[m, 2] * rotation[c, 2])
        for s in range(len(P)):
            if kept[m, s]:
                continue
            h0 = P[s, 0, 0] * X[0] + P[s, 0, 1] * X[1] + P[s, 0, 2] * X[2] + P[s, 0, 3]
            h1 = P[s, 1, 0] * X[0] + P[s, 1, 1] * X[1] + P[s, 1, 2] * X[2] + P[s, 1, 3]
            h2 = P[s, 2, 0] * X[0] + P[s, 2, 1] * X[1] + P[s, 2, 2] * X[2] + P[s, 2, 3]
            if not h2 > 0:
                continue
            u, v = h0 / h2, h1 / h2
            if 0 <= u < width and 0 <= v < height:
                out[m, s, 0], out[m, s, 1] = u, v


@njit(cache=True)
def fit_instant(P, back, centres, body, virtual_length, tables, work, limits, uv, area, variance, outliers):
    """Every vehicle of an instant (positioning.service's _estimate and predicted windows per vehicle). limits:
    (CHI2_READING, MAX_VARIANCE_FACTOR, OUTLIER_RATIO, MAX_REJECTED, REJECTED_RATIO, VARIANCE_SMOOTHING,
    OUTLIER_RESET). Returns per vehicle its status (NO_READINGS, POSE, UNRESOLVED, INCONSISTENT), the readings
    rejected (counted also for an UNRESOLVED pose whose covariance failed), SEEN's bitmask (bit N s + m),
    position (V, 3) m, quaternion (V, 4), attitude (V, 3) rad, covariance (V, 6, 6) and the predicted windows
    (V, N, S, 2) px (NaN: none); variance and outliers updated."""
    vehicles, n_markers, n_units = area.shape
    status, rejected = np.zeros(vehicles, np.int64), np.zeros(vehicles, np.int64)
    seen_mask = np.zeros(vehicles, np.int64)
    position, quaternion = np.full((vehicles, 3), np.nan), np.full((vehicles, 4), np.nan)
    attitude, covariance = np.full((vehicles, 3), np.nan), np.full((vehicles, 6, 6), np.nan)
    windows = np.full((vehicles, n_markers, n_units, 2), np.nan)
    for k in range(vehicles):
        _fit_vehicle(k, P, back, centres, body, virtual_length, tables, work, limits, uv, area, variance, outliers,
                     status, rejected, seen_mask, position, quaternion, attitude, covariance, windows)
    return status, rejected, seen_mask, position, quaternion, attitude, covariance, windows


@njit(cache=True)
def _fit_vehicle(k, P, back, centres, body, virtual_length, tables, work, limits, uv, area, variance, outliers,
                 status, rejected, seen_mask, position, quaternion, attitude, covariance, windows):
    """fit_instant's vehicle k, its rows of the outputs written."""
    n_markers, n_units = area.shape[1], area.shape[2]
    smoothing, outlier_ratio, outlier_reset = limits[5], limits[2], limits[6]
    readings = 0
    for m in range(n_markers):
        for s in range(n_units):
            if not np.isnan(uv[k, m, s, 0]):
                seen_mask[k] += 1 << (m + n_markers * s)
                readings += 1
    if readings == 0:
        return
    average = variance[k]
    try:
        outcome, dropped, chosen, kept_uv = _estimate(P, back, centres, uv[k], area[k], body, virtual_length,
                                                      tables, work, average, limits[:5])
    except Exception:  # numba catches only all: the per-vehicle path's LinAlgError, ZeroDivisionError
        status[k] = UNRESOLVED
        return
    status[k] = outcome
    if outcome == UNRESOLVED:
        return
    if outcome == INCONSISTENT:
        outliers[k] += 1
        if outliers[k] >= outlier_reset:
            variance[k] = np.nan
        return
    rejected[k] = dropped
    p, q, rotation, inverse, s2 = chosen
    if not np.isnan(average) and s2 * outlier_ratio >= average:
        s2 = average + smoothing * (s2 - average)
    angles = euler_from_quat(q)
    cov = covariance[k]
    _covariance(inverse, s2, angles, rotation, cov)
    if not np.all(np.isfinite(cov)):
        cov[:] = np.nan
        status[k] = UNRESOLVED
        return
    variance[k], outliers[k] = s2, 0
    position[k], quaternion[k], attitude[k] = p, q, angles
    kept = ~np.isnan(kept_uv[..., 0])
    if not kept.all():
        _windows(P, body, p, rotation, kept, windows[k])


class FleetFit:
    """fit_instant's fixed inputs for one rig and layout."""

    def __init__(self, rig: Rig, layout: Layout, limits: tuple):
        self.rig, self.layout = rig, layout
        self.tables = subset_tables(layout)
        self.work = scratch(len(layout.body), len(rig.P))
        self.limits = tuple(float(x) for x in limits)

    def __call__(self, uv: np.ndarray, area: np.ndarray, variance: np.ndarray, outliers: np.ndarray):
        """fit_instant of uv (V, N, S, 2), area (V, N, S); variance (V,), outliers (V,) updated."""
        return fit_instant(self.rig.P, self.rig.back, self.rig.centres, self.layout.body, self.layout.virtual_length,
                           self.tables, self.work, self.limits, uv, area, variance, outliers)
