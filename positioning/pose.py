"""A vehicle's pose from its markers' readings (3.5.2): structure reconstruction, then position and attitude.

1. Each marker seen by at least two units is triangulated alone (3.5.1, "distance" weighting by default:
   5 reweightings for "independent"; one for the structure methods, which only need the weights and a
   start). A first pose follows from them by step 3; its markers, which satisfy the structure, start step 2.
   Markers seen by one unit take part in step 2 too: their single ray still counts.
2. Structure reconstruction, the markers' positions x = (p_1 ... p_n) minimising phi_M (3.21), the sum of
   the weighted squared ray distances (weights of step 1, scaled to mean 1 per pose), either
   - "constrained" (3.23): subject to the exact structure phi_S = 0, solved by Newton's method on the KKT
     conditions of the Lagrangian phi_M + lambda^T phi_S (SQP with the exact Hessian). The constraints are a
     minimal independent set: the distances (3.22) of a base triangle (the three markers spanning the
     largest area), three distances to it for every marker off its plane, and for every marker in its plane
     the affine condition p_k = sum_j w_j p_j of the design (for the square: the midpoints of the diagonals
     coincide); or
   - "penalty" (3.24)-(3.25): phi_M + c phi_S with the squared-distance errors of every pair, plus the
     midpoint (affine) condition with weight c_mid, by Gauss-Newton.
   "independent" skips this step (the thesis's starting point).
3. Extraction: the origin O_V (the centre of gravity) from every triple of markers by (3.27)-(3.29),
   averaged; the rotation by least squares over the markers shifted to O_V plus a virtual marker on the
   markers' plane normal (against the rank deficiency of planar layouts), made orthonormal as the rotation
   part of the quaternion of Bar-Itzhack's method (the eigenvector of the 4 x 4 matrix K3 built from it).

Fewer than three markers seen by two or more units: no pose (None); the attitude is not observable from
two markers and the centre of gravity, 3 cm below them, not without it.

Frames: K_E z up, m; body K_V FLU at the centre of gravity; quaternions (w, x, y, z) rotate body -> K_E.
"""

from itertools import combinations
from typing import NamedTuple

import numpy as np
from numba import njit

from positioning.marker import Rig, ray_distance_weights, ray_normal_equations, rays, solve_rays

#: Section 3.6's layout (body FLU, m): a square with a 20 cm diagonal along the arms, 3 cm above the CoG.
THESIS_MARKERS = np.array([[0.1, 0.0, 0.03], [0.0, 0.1, 0.03], [-0.1, 0.0, 0.03], [0.0, -0.1, 0.03]])
METHODS = ("constrained", "penalty", "independent")
PENALTY_C = 1e4  # c of (3.25), m^-2, with ray weights of mean 1: a pair is ~3000x stiffer than a ray
PENALTY_C_MID = 1e5  # weight of the midpoint condition, larger than the distances' (section 3.6)


class Pose(NamedTuple):
    position: np.ndarray  # (3,) centre of gravity in K_E, m
    quaternion: np.ndarray  # (4,) w, x, y, z: body FLU -> K_E
    markers: np.ndarray  # (N, 3) reconstructed markers in K_E, m; NaN where not used


class Subset(NamedTuple):
    """What extraction and the structure step need for one subset of the layout's markers (precomputed)."""

    r0sq: np.ndarray  # (k,) squared design lengths of the constrained distances, m^2
    incidence: np.ndarray  # (k, n) +1 / -1 at each constrained pair's markers
    pair_hessians: np.ndarray  # (k, 3n, 3n) Hessians of the constraints |p_i - p_j|^2 - r0^2
    affine: np.ndarray  # (3a, 3n) the affine conditions A x = 0, x = (p_1 ... p_n)
    affine_normal: np.ndarray  # (3n, 3n) A^T A
    all_r0sq: np.ndarray  # (K,) squared lengths of every pair, for the penalty
    all_incidence: np.ndarray  # (K, n)
    triples: np.ndarray  # (t, 3) the non-degenerate triples
    abg: np.ndarray  # (t, 3) alpha, beta, gamma of (3.28)-(3.29) per triple
    base: int  # the base triangle's index in triples
    pinv: np.ndarray  # (3, n + 1) pseudo-inverse of [body; virtual marker] for the rotation LS


class Layout:
    """A vehicle's marker layout (body FLU, m, relative to the CoG) with its subsets precomputed on first use.
    The virtual marker stands `virtual_length` (m; default: the layout's radius) off the markers' centroid
    along the base triangle's normal."""

    def __init__(self, body=THESIS_MARKERS, virtual_length: float | None = None):
        self.body = np.asarray(body, float)
        spread = np.linalg.norm(self.body - self.body.mean(axis=0), axis=1).max()
        self.virtual_length = spread if virtual_length is None else virtual_length
        self._subsets: dict[bytes, Subset | None] = {}

    def subset(self, present: np.ndarray) -> Subset | None:
        """The subset of the markers flagged in present (bool (N,)); None if no three of them span a plane."""
        key = np.asarray(present, bool).tobytes()
        if key not in self._subsets:
            self._subsets[key] = _make_subset(self.body, np.flatnonzero(present), self.virtual_length)
        return self._subsets[key]


_NEXT, _PREV = [1, 2, 0], [2, 0, 1]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (np.cross is slow for small arrays)."""
    return a[..., _NEXT] * b[..., _PREV] - a[..., _PREV] * b[..., _NEXT]


def _incidence(pairs: np.ndarray, n: int) -> np.ndarray:
    e = np.zeros((len(pairs), n))
    e[np.arange(len(pairs)), pairs[:, 0]] = 1.0
    e[np.arange(len(pairs)), pairs[:, 1]] = -1.0
    return e


def _make_subset(layout_body: np.ndarray, index: np.ndarray, virtual_length: float) -> Subset | None:
    body = layout_body[index]
    n = len(body)
    scale = np.linalg.norm(body - body.mean(axis=0), axis=1).max() if n else 0.0

    def normal(t):
        return _cross(body[t[1]] - body[t[0]], body[t[2]] - body[t[0]])

    triples = [t for t in combinations(range(n), 3) if np.linalg.norm(normal(t)) > 1e-6 * scale**2]
    if not triples:
        return None
    base = triples[int(np.argmax([np.linalg.norm(normal(t)) for t in triples]))]
    i, j, k = base
    nb = normal(base) / np.linalg.norm(normal(base))
    frame = np.column_stack([body[j] - body[i], body[k] - body[i], nb])
    pairs, affine = [(i, j), (j, k), (i, k)], []
    for m in sorted(set(range(n)) - set(base)):
        a, b, off_plane = np.linalg.solve(frame, body[m] - body[i])
        if abs(off_plane) < 1e-9 * scale:  # in the base plane: p_m = (1 - a - b) p_i + a p_j + b p_k
            row = np.zeros(n)
            row[[m, i, j, k]] = 1.0, -(1.0 - a - b), -a, -b
            affine.append(row)
        else:
            pairs += [(m, i), (m, j), (m, k)]
    pairs = np.array(pairs)
    incidence = _incidence(pairs, n)
    hessians = np.stack([2.0 * np.kron(np.outer(e, e), np.eye(3)) for e in incidence])
    all_pairs = np.array(list(combinations(range(n), 2)))
    virtual = body.mean(axis=0) + virtual_length * nb
    affine = np.kron(np.array(affine).reshape(-1, n), np.eye(3))
    return Subset(_sq_lengths(body, pairs), incidence, hessians, affine, affine.T @ affine, _sq_lengths(body, all_pairs),
                  _incidence(all_pairs, n), np.array(triples), np.array([_plane_coordinates(body, t) for t in triples]),
                  triples.index(base), np.linalg.pinv(np.vstack([body, virtual])))


def _plane_coordinates(body: np.ndarray, tri) -> np.ndarray:
    """alpha, beta, gamma (3,) with body[tri[0]] = alpha v1 + beta v2 + gamma n (3.27)-(3.29)."""
    p0, p1, p2 = body[list(tri)]
    v1, v2 = p1 - p0, p2 - p0
    n = _cross(v1, v2)
    return np.linalg.solve(np.column_stack([v1, v2, n / np.linalg.norm(n)]), p0)


def _sq_lengths(body: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    return np.sum((body[pairs[:, 0]] - body[pairs[:, 1]]) ** 2, axis=1)


# ----- extraction -----
def _k3(M: np.ndarray) -> np.ndarray:
    """Bar-Itzhack's symmetric 4 x 4 K3 of a 3 x 3 matrix M, for the quaternion order (x, y, z, w)."""
    return np.array([
        [M[0, 0] - M[1, 1] - M[2, 2], M[1, 0] + M[0, 1], M[2, 0] + M[0, 2], M[2, 1] - M[1, 2]],
        [M[1, 0] + M[0, 1], M[1, 1] - M[0, 0] - M[2, 2], M[2, 1] + M[1, 2], M[0, 2] - M[2, 0]],
        [M[2, 0] + M[0, 2], M[2, 1] + M[1, 2], M[2, 2] - M[0, 0] - M[1, 1], M[1, 0] - M[0, 1]],
        [M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1], M[0, 0] + M[1, 1] + M[2, 2]]]) / 3.0


_K3_LINEAR = np.stack([_k3(e.reshape(3, 3)).reshape(16) for e in np.eye(9)], axis=1)  # K3 = (16, 9) @ vec(M)


def quaternion_from_matrix(M: np.ndarray) -> np.ndarray:
    """Bar-Itzhack's quaternion (w, x, y, z) of a nearly orthonormal body -> K_E matrix M: the eigenvector of
    the largest eigenvalue of K3 (for a rotation matrix, its exact quaternion), w >= 0. It is the rotation
    nearest to M (maximising trace(R^T M))."""
    return _quaternion_from_matrix(np.ascontiguousarray(M, dtype=float))


@njit(cache=True)
def _quaternion_from_matrix(M):
    x, y, z, w = np.linalg.eigh((_K3_LINEAR @ M.copy().reshape(9)).reshape(4, 4))[1][:, -1]
    sign = 1.0 if w >= 0 else -1.0
    return np.array([sign * w, sign * x, sign * y, sign * z])


def extract_pose(points: np.ndarray, sub: Subset, virtual_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) of O_V in K_E, m, and quaternion (4,) from the reconstructed markers (n, 3) of a subset.

    The origin by (3.27)-(3.29) from every triple, averaged (p0 - (alpha v1 + beta v2 + gamma n)); then the
    LS matrix M = argmin sum |M b_m - (p_m - O_V)|^2 over the markers and the virtual marker (the markers'
    centroid plus virtual_length, m, along the base triangle's normal), and its quaternion."""
    return _extract_pose(np.ascontiguousarray(points, dtype=float), sub.triples, sub.abg, sub.base, sub.pinv,
                         virtual_length)


@njit(cache=True)
def _extract_pose(points, triples, abg, base, pinv, virtual_length):
    n = len(points)
    origin, base_normal = np.zeros(3), np.zeros(3)
    for t in range(len(triples)):
        p0 = points[triples[t, 0]]
        v1, v2 = points[triples[t, 1]] - p0, points[triples[t, 2]] - p0
        normal = np.array([v1[1] * v2[2] - v1[2] * v2[1], v1[2] * v2[0] - v1[0] * v2[2], v1[0] * v2[1] - v1[1] * v2[0]])
        normal /= np.sqrt(normal @ normal)
        origin += p0 - abg[t, 0] * v1 - abg[t, 1] * v2 - abg[t, 2] * normal
        if t == base:
            base_normal = normal
    origin /= len(triples)
    shifted = np.empty((n + 1, 3))
    for i in range(n):
        shifted[i] = points[i] - origin
    centroid = np.zeros(3)
    for i in range(n):
        centroid += points[i]
    shifted[n] = centroid / n + virtual_length * base_normal - origin
    return origin, _quaternion_from_matrix((pinv @ shifted).T)


@njit(cache=True)
def rotation_matrix(q) -> np.ndarray:
    """Body -> K_E rotation matrix of the unit quaternion (w, x, y, z), an array (4,)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


# ----- structure reconstruction -----
@njit(cache=True)
def _pair_terms(x: np.ndarray, incidence: np.ndarray, r0sq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Squared-distance errors (k,) and their Jacobian (k, 3n) at markers x (n, 3)."""
    diff = incidence @ x
    k, n = incidence.shape
    errors, J = np.empty(k), np.empty((k, 3 * n))
    for p in range(k):
        errors[p] = diff[p] @ diff[p] - r0sq[p]
        for i in range(n):
            for c in range(3):
                J[p, 3 * i + c] = 2.0 * incidence[p, i] * diff[p, c]
    return errors, J


def _block_diag(H: np.ndarray) -> np.ndarray:
    """(3n, 3n) block diagonal of H (n, 3, 3)."""
    n = len(H)
    big = np.zeros((n, 3, n, 3))
    big[np.arange(n), :, np.arange(n), :] = H
    return big.reshape(3 * n, 3 * n)


def constrained_markers(H: np.ndarray, g: np.ndarray, x0: np.ndarray, sub: Subset, iterations: int = 20,
                        tol: float = 1e-6) -> np.ndarray:
    """(3.23): the markers (n, 3) minimising phi_M = 1/2 x^T H x - g^T x (H (n, 3, 3), g (n, 3) per marker)
    subject to the subset's distance and affine constraints h(x) = 0, from x0 (n, 3), until the step is below
    tol (m). Newton steps on the KKT conditions of the Lagrangian phi_M + lambda^T h,
    [[H + sum_d lambda_d nabla^2 h_d, J^T], [J, 0]] [dx; lambda+] = [-(H x - g); -h],
    halved while they do not decrease the exact penalty phi_M + mu |h|_1 (mu > max |lambda|), which keeps very
    noisy frames from wandering; steps below 0.1 mm are taken whole (quadratic convergence)."""
    n, kd, ka = len(x0), len(sub.r0sq), len(sub.affine)
    m = 3 * n
    Hb, gb = _block_diag(H), g.reshape(-1)
    kkt = np.zeros((m + kd + ka, m + kd + ka))
    kkt[:m, m + kd:] = sub.affine.T
    kkt[m + kd:, :m] = sub.affine
    x, lam, mu = x0.reshape(-1).copy(), np.zeros(kd), 0.0

    def merit(x, h):
        return x @ (0.5 * Hb @ x - gb) + mu * (np.abs(h).sum() + np.abs(sub.affine @ x).sum())

    for _ in range(iterations):
        h, J = _pair_terms(x.reshape(n, 3), sub.incidence, sub.r0sq)
        kkt[:m, :m] = Hb + (lam @ sub.pair_hessians.reshape(kd, -1)).reshape(m, m)
        kkt[:m, m:m + kd] = J.T
        kkt[m:m + kd, :m] = J
        step = np.linalg.solve(kkt, np.concatenate([gb - Hb @ x, -h, -sub.affine @ x]))
        dx, alpha = step[:m], 1.0
        if np.abs(dx).max() > 1e-4:
            mu = max(mu, 2.0 * np.abs(step[m:]).max())
            before = merit(x, h)
            while alpha > 1.0 / 64 and merit(x + alpha * dx, _pair_errors(x + alpha * dx, n, sub)) > before:
                alpha *= 0.5
        x = x + alpha * dx
        lam += alpha * (step[m:m + kd] - lam)
        if alpha * np.abs(dx).max() < tol:
            break
    return x.reshape(n, 3)


def _pair_errors(x: np.ndarray, n: int, sub: Subset) -> np.ndarray:
    """The constrained squared-distance errors (k,) at markers x (3n,)."""
    diff = sub.incidence @ x.reshape(n, 3)
    return (diff * diff).sum(axis=1) - sub.r0sq


def penalty_markers(H: np.ndarray, g: np.ndarray, x0: np.ndarray, sub: Subset, c: float = PENALTY_C,
                    c_mid: float = PENALTY_C_MID, iterations: int = 10, tol: float = 1e-6) -> np.ndarray:
    """(3.24)-(3.25): the markers (n, 3) minimising phi_M + c sum_pairs (r^2 - r0^2)^2 + c_mid/2 |A x|^2 (A the
    affine conditions) over every pair of markers, by Gauss-Newton from x0 (n, 3) until the step is below
    tol (m)."""
    return _penalty_markers(np.ascontiguousarray(H, dtype=float), np.ascontiguousarray(g, dtype=float).reshape(-1),
                            np.ascontiguousarray(x0, dtype=float), sub.affine_normal, sub.all_incidence, sub.all_r0sq,
                            c, c_mid, iterations, tol)


@njit(cache=True)
def _penalty_markers(H, gb, x0, affine_normal, incidence, r0sq, c, c_mid, iterations, tol):
    n = len(x0)
    fixed = c_mid * affine_normal
    for i in range(n):
        fixed[3 * i:3 * i + 3, 3 * i:3 * i + 3] += H[i]
    x = x0.copy().reshape(-1)
    for _ in range(iterations):
        rho, J = _pair_terms(x.reshape(n, 3), incidence, r0sq)
        step = np.linalg.solve(fixed + 2.0 * c * J.T @ J, gb - fixed @ x - 2.0 * c * J.T @ rho)
        x += step
        if np.abs(step).max() < tol:
            break
    return x.reshape(n, 3)


def reconstruct_markers(rig: Rig, uv: np.ndarray, area: np.ndarray, layout: Layout, method: str = "constrained",
                        weighting: str = "distance") -> np.ndarray | None:
    """Steps 1-2: the markers (N, 3) in K_E, m (NaN where not used) from the readings uv (N, S, 2) px and area
    (N, S) px^2 (NaN where missing; N the layout's markers in order); None with fewer than three markers seen
    by two units or more."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    r = rays(rig, uv)
    points, weights = solve_rays(r, area, weighting, iterations=5 if method == "independent" else 1)
    located = r.seen.sum(axis=1) >= 2
    sub = layout.subset(located) if located.sum() >= 3 else None
    if sub is None:
        return None
    if method == "independent":
        return np.where(located[:, None], points, np.nan)
    used = r.seen.any(axis=1)
    area = np.ascontiguousarray(area, dtype=float)
    H, g, start = _structure_inputs(points, located, used, sub.triples, sub.abg, sub.base, sub.pinv,
                                    layout.virtual_length, layout.body, r.dirs, r.seen, r.along, r.terms, weights,
                                    area, weighting == "distance")
    if not np.array_equal(used, located):
        sub = layout.subset(used)
    solve = constrained_markers if method == "constrained" else penalty_markers
    markers = np.full((len(uv), 3), np.nan)
    markers[used] = solve(H, g, start, sub)
    return markers


@njit(cache=True)
def _structure_inputs(points, located, used, triples, abg, base, pinv, virtual_length, body, dirs, seen, along, terms,
                      weights, area, reweigh_single):
    """The structure step's H, g (3.21) and start (the used markers placed at the first pose, from the located
    ones), with a lone ray's weight taken at that pose's distance when reweigh_single ("distance" weighting)."""
    position, q = _extract_pose(points[located], triples, abg, base, pinv, virtual_length)
    start = position + body @ rotation_matrix(q).T.copy()  # the first pose's markers: a feasible start
    single = used & ~located
    if reweigh_single and single.any():
        inv_area = np.where(seen, 1.0 / np.where(seen, area, 1.0), 0.0)
        lone = ray_distance_weights(dirs, seen, along, inv_area, start)
        weights = weights.copy()
        for m in np.flatnonzero(single):
            weights[m] = lone[m]
    H, g = _used_normal_equations(terms, seen, weights, used)
    return H, g, start[used]


@njit(cache=True)
def _used_normal_equations(terms, seen, weights, used):
    """H, g of (3.13) for the used markers, with their ray weights scaled to mean 1."""
    index = np.flatnonzero(used)
    w = weights[index] * seen[index]
    w = w * (seen[index].sum() / w.sum())
    return ray_normal_equations(terms[index], w)


def estimate_pose(rig: Rig, uv: np.ndarray, area: np.ndarray, layout: Layout, method: str = "constrained",
                  weighting: str = "distance") -> Pose | None:
    """The vehicle's pose from its readings uv (N, S, 2) px and area (N, S) px^2 (NaN where missing; N the
    layout's markers in order): reconstruct_markers, then step 3. None with fewer than three markers seen by
    two units or more."""
    markers = reconstruct_markers(rig, uv, area, layout, method, weighting)
    if markers is None:
        return None
    used = ~np.isnan(markers[:, 0])
    return Pose(*extract_pose(markers[used], layout.subset(used), layout.virtual_length), markers)
