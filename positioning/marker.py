"""A single marker's position from its projecting rays (3.5.1), and the back-projection for re-acquisition.

The squared distance of p from the ray of unit i (3.7)-(3.9) is (p - f_i)^T V_i^T V_i (p - f_i) / v_i^T v_i
with V_i = [v_i x]; since V^T V = |v|^2 I - v v^T this is (p - f_i)^T A_i (p - f_i), A_i = I - d_i d_i^T,
d_i the ray's unit direction and f_i the unit's pinhole. Minimising sum_i c_i d_i^2 gives (3.13):
p = (sum c_i A_i)^-1 sum c_i A_i f_i. The weights c_i:

- "plain" (3.10): 1 for every unit that tracks the marker;
- "area" (3.15): 1 / A_i, the window's area (px^2);
- "distance" (3.19): 1 / (A_i d_pr,i^2), d_pr,i = (p - f_i) . d_i the distance along the ray (3.16), taken
  from the previous estimate: starting from the plain solution, each of `iterations` steps solves (3.13) with
  the weights of the last one (the fixed point of (3.20)'s reweighting).

Arrays: uv (N, S, 2) px for N markers and S units, NaN where unit s does not see marker m; area (N, S) px^2.
"""

from typing import NamedTuple, Sequence

import numpy as np
from numba import njit

from positioning.camera import IMAGE_SIZE_PX, Camera

WEIGHTINGS = ("plain", "area", "distance")


class Rig(NamedTuple):
    """The units of one room, stacked for vectorised use."""

    back: np.ndarray  # (S, 3, 3) R^T K^-1: homogeneous pixel -> K_E direction
    centres: np.ndarray  # (S, 3) pinholes in K_E, m
    P: np.ndarray  # (S, 3, 4) projection matrices (3.4)

    @classmethod
    def from_cameras(cls, cameras: Sequence[Camera]) -> "Rig":
        back = np.stack([cam.R.T @ np.linalg.inv(cam.K) for cam in cameras])
        return cls(back, np.stack([np.asarray(cam.c, float) for cam in cameras]), np.stack([cam.P for cam in cameras]))


def observations(readings, unit_ids: Sequence[int], marker_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """uv (N, S, 2) and area (N, S) arrays, NaN where missing, from readings with attributes unit_id, marker_id,
    u, v, area (e.g. sim.sensor_units.Reading); unknown units or markers are ignored."""
    rows = {m: i for i, m in enumerate(marker_ids)}
    cols = {s: j for j, s in enumerate(unit_ids)}
    uv = np.full((len(marker_ids), len(unit_ids), 2), np.nan)
    area = np.full((len(marker_ids), len(unit_ids)), np.nan)
    for r in readings:
        i, j = rows.get(r.marker_id), cols.get(r.unit_id)
        if i is not None and j is not None:
            uv[i, j] = r.u, r.v
            area[i, j] = r.area
    return uv, area


class Rays(NamedTuple):
    """The projecting rays of N markers in S units, with the per-ray terms of (3.13)."""

    dirs: np.ndarray  # (N, S, 3) unit directions in K_E, zero where missing
    seen: np.ndarray  # (N, S) bool, the rays present
    along: np.ndarray  # (N, S) d . f, m
    terms: np.ndarray  # (N, S, 13) d d^T (9, flattened), A f = f - d (d . f) (3, m), 1


def rays(rig: Rig, uv: np.ndarray) -> Rays:
    """The rays through the window centres uv (N, S, 2) px."""
    return Rays(*_rays(rig.back, rig.centres, np.ascontiguousarray(uv, dtype=float)))


@njit(cache=True)
def _rays(back, centres, uv):
    n_markers, n_units = uv.shape[0], uv.shape[1]
    dirs, seen = np.zeros((n_markers, n_units, 3)), np.zeros((n_markers, n_units), np.bool_)
    along, terms = np.zeros((n_markers, n_units)), np.zeros((n_markers, n_units, 13))
    for m in range(n_markers):
        for s in range(n_units):
            u, v = uv[m, s, 0], uv[m, s, 1]
            if np.isnan(u):
                continue
            d = back[s, :, 0] * u + back[s, :, 1] * v + back[s, :, 2]  # R^T K^-1 (u, v, 1)
            d /= np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            seen[m, s] = True
            dirs[m, s] = d
            a = d[0] * centres[s, 0] + d[1] * centres[s, 1] + d[2] * centres[s, 2]
            along[m, s] = a
            for i in range(3):
                for j in range(3):
                    terms[m, s, 3 * i + j] = d[i] * d[j]
                terms[m, s, 9 + i] = centres[s, i] - d[i] * a
            terms[m, s, 12] = 1.0
    return dirs, seen, along, terms


def normal_equations(r: Rays, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """H (N, 3, 3) = sum_i c_i A_i and g (N, 3) = sum_i c_i A_i f_i of (3.13) for weights c (N, S) (zero
    for missing rays): the cost of marker m is 1/2 p^T H p - g^T p + const."""
    return ray_normal_equations(r.terms, np.ascontiguousarray(weights, dtype=float))


@njit(cache=True)
def ray_normal_equations(terms, weights):
    """normal_equations from the rays' terms (N, S, 13) (compiled; callable from other kernels)."""
    n_markers = terms.shape[0]
    H, g = np.zeros((n_markers, 3, 3)), np.zeros((n_markers, 3))
    for m in range(n_markers):
        t = weights[m] @ terms[m]
        for i in range(3):
            for j in range(3):
                H[m, i, j] = -t[3 * i + j]
            H[m, i, i] += t[12]
            g[m, i] = t[9 + i]
    return H, g


@njit(cache=True)
def _solve(H, g, ok):
    """H^-1 g per marker by Cramer's rule (H is a sum of at least two projectors on non-parallel rays: symmetric
    positive definite); NaN where not ok (fewer than two rays)."""
    points = np.full(g.shape, np.nan)
    for m in range(len(g)):
        if not ok[m]:
            continue
        a = H[m]
        c0 = a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1]  # cofactors of the first row
        c1 = a[1, 2] * a[2, 0] - a[1, 0] * a[2, 2]
        c2 = a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]
        det = a[0, 0] * c0 + a[0, 1] * c1 + a[0, 2] * c2
        b = g[m]
        points[m, 0] = (b[0] * c0 + b[1] * (a[0, 2] * a[2, 1] - a[0, 1] * a[2, 2])
                        + b[2] * (a[0, 1] * a[1, 2] - a[0, 2] * a[1, 1])) / det
        points[m, 1] = (b[0] * c1 + b[1] * (a[0, 0] * a[2, 2] - a[0, 2] * a[2, 0])
                        + b[2] * (a[0, 2] * a[1, 0] - a[0, 0] * a[1, 2])) / det
        points[m, 2] = (b[0] * c2 + b[1] * (a[0, 1] * a[2, 0] - a[0, 0] * a[2, 1])
                        + b[2] * (a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0])) / det
    return points


def triangulate(rig: Rig, uv: np.ndarray, area: np.ndarray | None = None, weighting: str = "plain",
                iterations: int = 5) -> np.ndarray:
    """Marker positions (N, 3) in K_E, m, by (3.13) with the weighting "plain", "area" or "distance" (area
    needed for the last two); NaN for markers seen by fewer than two units. uv (N, S, 2), or one marker's
    (S, 2) with area (S,)."""
    single = uv.ndim == 2
    if single:
        uv, area = uv[None], None if area is None else np.asarray(area)[None]
    points = solve_rays(rays(rig, uv), area, weighting, iterations)[0]
    return points[0] if single else points


def solve_rays(r: Rays, area: np.ndarray | None, weighting: str = "distance",
               iterations: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) (NaN where fewer than two rays) and the weights (N, S) used (zero for missing rays)."""
    if weighting not in WEIGHTINGS:
        raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    if area is None and weighting != "plain":
        raise ValueError(f"the {weighting!r} weighting needs the windows' areas")
    area = np.ones(r.seen.shape) if area is None else np.ascontiguousarray(area, dtype=float)
    return _solve_rays(r.dirs, r.seen, r.along, r.terms, area, WEIGHTINGS.index(weighting), iterations)


@njit(cache=True)
def _solve_rays(dirs, seen, along, terms, area, weighting, iterations):
    ok = seen.sum(axis=1) >= 2
    weights = seen.astype(np.float64)
    points = _solve(*ray_normal_equations(terms, weights), ok)
    if weighting == 0:  # plain
        return points, weights
    inv_area = np.where(seen, 1.0 / np.where(seen, area, 1.0), 0.0)
    if weighting == 1:  # area
        return _solve(*ray_normal_equations(terms, inv_area), ok), inv_area
    for _ in range(iterations):
        weights = ray_distance_weights(dirs, seen, along, inv_area, points)
        points = _solve(*ray_normal_equations(terms, weights), ok)
    return points, weights


@njit(cache=True)
def ray_distance_weights(dirs, seen, along, inv_area, points):
    """Weights (3.19) c_i / (A_i d_pr,i^2) (1/(px^2 m^2)) at estimated points (N, 3), d_pr,i = (p - f_i) . d_i
    (3.16), from a Rays' dirs, seen and along; inv_area (N, S) holds c_i / A_i (zero for missing rays). NaN for
    markers without a point (compiled; callable from other kernels)."""
    weights = np.empty(inv_area.shape)
    for m in range(inv_area.shape[0]):
        for s in range(inv_area.shape[1]):
            d_pr = dirs[m, s] @ points[m] - along[m, s]
            weights[m, s] = inv_area[m, s] / (d_pr * d_pr if seen[m, s] else 1.0)
    return weights


def back_project(cameras: Rig | Sequence[Camera], points) -> np.ndarray:
    """Predicted window centres (S, 2) px of a K_E point (3,), or (N, S, 2) of points (N, 3), in every unit;
    NaN where the point is behind a unit or off its panel. The central unit sends these to units that lost a
    marker (3.5.1)."""
    rig = cameras if isinstance(cameras, Rig) else Rig.from_cameras(cameras)
    pts = np.asarray(points, float)
    h = np.einsum("sij,nj->nsi", rig.P[:, :, :3], pts.reshape(-1, 3)) + rig.P[:, :, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = h[..., :2] / h[..., 2:3]
    w, hgt = IMAGE_SIZE_PX
    ok = (h[..., 2] > 0) & (uv[..., 0] >= 0) & (uv[..., 0] < w) & (uv[..., 1] >= 0) & (uv[..., 1] < hgt)
    uv = np.where(ok[..., None], uv, np.nan)
    return uv[0] if pts.ndim == 1 else uv
