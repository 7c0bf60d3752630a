"""The constants and distance measures of 4.4: premise (4.10), d'_s (4.13), the unified distance (4.14)-(4.24).

Positions are 3-vectors in K_E (m). A motion is piecewise linear in the step's normalised time tau in [0, 1]
(every mover of a step starts at tau = 0 and stops at tau = 1), given by breakpoints (tau_k, p_k).
"""

import math

import numba
import numpy as np

#: c of premise (4.10): start and target spacings must exceed c ds.
PREMISE_C = 4.0 / math.sqrt(7.0)
#: Segments at least (2/sqrt3) ds long bring every intermediate point closer to the target (Fig. 4.8).
EQUILATERAL_C = 2.0 / math.sqrt(3.0)
#: The spacing at which trapped targets are solvable in one step (Fig. 4.9) and CAPT's premise.
TRAPPED_C = math.sqrt(2.0)


def increased_distance(c: float, ds: float) -> float:
    """d'_s of (4.13), m: the chord from S to where the capsule of radius ds meets the sphere of radius c ds."""
    return ds * c * math.sqrt(2.0 * (1.0 - math.sqrt(1.0 - 1.0 / c**2)))


def trapped_min_distance(c: float, ds: float) -> float:
    """(4.24), m: the least distance between two vehicles of the final (trapped) step, (c^2 / 2) ds."""
    return 0.5 * c**2 * ds


@numba.njit(cache=True)
def point_segment_distance(p, a, b):
    """Distance (m) of point p from segment ab (Def. 4.4.3's safety region (4.12))."""
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ap0, ap1, ap2 = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    den = ab0 * ab0 + ab1 * ab1 + ab2 * ab2
    s = 0.0
    if den > 0.0:
        s = min(1.0, max(0.0, (ap0 * ab0 + ap1 * ab1 + ap2 * ab2) / den))
    d0, d1, d2 = ap0 - s * ab0, ap1 - s * ab1, ap2 - s * ab2
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@numba.njit(cache=True)
def segment_segment_distance(p0, p1, q0, q1):
    """Time-free distance (m) between segments p0p1 and q0q1 (Def. 4.4.3's conflict), closest points clamped."""
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = d1 @ d1
    e = d2 @ d2
    f = d2 @ r
    eps = 1e-18
    if a <= eps and e <= eps:
        return math.sqrt(r @ r)
    if a <= eps:
        s = 0.0
        t = min(1.0, max(0.0, f / e))
    else:
        c = d1 @ r
        if e <= eps:
            t = 0.0
            s = min(1.0, max(0.0, -c / a))
        else:
            b = d1 @ d2
            den = a * e - b * b
            s = 0.0
            if den > eps * a * e:
                s = min(1.0, max(0.0, (b * f - c * e) / den))
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(1.0, max(0.0, -c / a))
            elif t > 1.0:
                t = 1.0
                s = min(1.0, max(0.0, (b - c) / a))
    w = p0 + s * d1 - q0 - t * d2
    return math.sqrt(w @ w)


@numba.njit(cache=True)
def synchronised_distance(p0, p1, q0, q1):
    """(4.15): least distance (m) of two vehicles moving p0 -> p1 and q0 -> q1 that start and stop together.

    With gamma the fraction still to go (4.14), d(gamma) = gamma (p0 - q0) + (1 - gamma)(p1 - q1); its minimum
    over gamma in [0, 1] is at gamma* = clip(b.(b - a) / |a - b|^2), a = p0 - q0, b = p1 - q1.
    """
    a0, a1, a2 = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    b0, b1, b2 = p1[0] - q1[0], p1[1] - q1[1], p1[2] - q1[2]
    e0, e1, e2 = a0 - b0, a1 - b1, a2 - b2
    den = e0 * e0 + e1 * e1 + e2 * e2
    g = 0.0
    if den > 0.0:
        g = min(1.0, max(0.0, -(b0 * e0 + b1 * e1 + b2 * e2) / den))
    d0, d1, d2 = b0 + g * e0, b1 + g * e1, b2 + g * e2
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


@numba.njit(cache=True)
def _position_at(tau, pos, t):
    """Position of a piecewise-linear motion (breakpoints tau, pos) at normalised time t (held outside)."""
    k = tau.shape[0]
    if t <= tau[0]:
        return pos[0].copy()
    if t >= tau[k - 1]:
        return pos[k - 1].copy()
    j = 0
    while tau[j + 1] < t:
        j += 1
    span = tau[j + 1] - tau[j]
    w = 0.0 if span <= 0.0 else (t - tau[j]) / span
    return pos[j] + w * (pos[j + 1] - pos[j])


@numba.njit(cache=True)
def motion_distance(tau_a, pos_a, tau_b, pos_b):
    """Least distance (m) between two piecewise-linear motions on the same normalised clock tau in [0, 1].

    Between consecutive breakpoints of either motion both move linearly, so the relative position is linear and
    its least norm is (4.15)'s closed form on that interval.
    """
    na = tau_a.shape[0]
    nb = tau_b.shape[0]
    times = np.empty(na + nb + 2)
    times[:na] = tau_a
    times[na:na + nb] = tau_b
    times[na + nb] = 0.0
    times[na + nb + 1] = 1.0
    times = np.sort(times)
    best = np.inf
    prev_a = _position_at(tau_a, pos_a, times[0])
    prev_b = _position_at(tau_b, pos_b, times[0])
    for i in range(1, times.shape[0]):
        cur_a = _position_at(tau_a, pos_a, times[i])
        cur_b = _position_at(tau_b, pos_b, times[i])
        d = synchronised_distance(prev_a, cur_a, prev_b, cur_b)
        if d < best:
            best = d
        prev_a = cur_a
        prev_b = cur_b
    return best


@numba.njit(cache=True)
def point_path_distance(p, pos):
    """Least distance (m) of a standing point p from the polyline through the rows of pos."""
    best = math.sqrt((p - pos[0]) @ (p - pos[0]))
    for j in range(pos.shape[0] - 1):
        d = point_segment_distance(p, pos[j], pos[j + 1])
        if d < best:
            best = d
    return best


def min_pairwise_distance(points: np.ndarray) -> tuple[float, int, int]:
    """Least distance (m) among the rows of points and the pair (i, j) that has it."""
    diff = points[:, None, :] - points[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    np.fill_diagonal(dist, np.inf)
    i, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
    return float(dist[i, j]), int(min(i, j)), int(max(i, j))
