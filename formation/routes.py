"""Candidate routes of Table 4.1 and their dual graph: feasibility, preselection, adjacency (4.4.1, 4.4.3).

A direct route is a straight segment from an occupied start to an empty target. It is feasible when every
vehicle that does not move and every fixed point (malfunctioning vehicle, obstacle) is at least ds from it;
two routes are adjacent in the dual graph G_d when their starts and targets differ and the unified,
synchronised distance (4.15) of their vehicles stays at least ds.
"""

import numba
import numpy as np

from formation.distance import (
    motion_distance,
    point_segment_distance,
    segment_segment_distance,
    synchronised_distance,
)


def spread_ranks(available: int, keep: int) -> np.ndarray:
    """Preselection (4.4.4): the rank indices round(k (m - 1) / (n - 1)), k = 0..n-1, of m = available routes.

    m = 5, n = 3 keeps the 1st, 3rd and 5th shortest; all when m <= n. The shortest is always kept.
    """
    if available <= keep:
        return np.arange(available)
    if keep == 1:
        return np.zeros(1, dtype=np.int64)
    ranks = np.floor(np.arange(keep) * (available - 1) / (keep - 1) + 0.5).astype(np.int64)
    return np.unique(ranks)


@numba.njit(cache=True)
def feasible_routes(starts, targets, obstacles, own_obstacle, ds):
    """feasible[i, j]: segment starts[i] -> targets[j] keeps at least ds (m) from every obstacle row.

    own_obstacle[i] is the obstacle row that is start i's own vehicle (skipped), or -1.
    """
    ns = starts.shape[0]
    nt = targets.shape[0]
    out = np.ones((ns, nt), dtype=np.bool_)
    for i in range(ns):
        for j in range(nt):
            for k in range(obstacles.shape[0]):
                if k == own_obstacle[i]:
                    continue
                if point_segment_distance(obstacles[k], starts[i], targets[j]) < ds:
                    out[i, j] = False
                    break
    return out


@numba.njit(cache=True)
def direct_adjacency(p0, p1, start_id, target_id, ds, synchronised):
    """Dual graph of direct routes p0[r] -> p1[r] (m): adjacent when starts and targets differ and their
    distance is at least ds: the synchronised distance (4.15), or with synchronised False Def. 4.4.3's time-free
    distance of the segments."""
    n = p0.shape[0]
    adj = np.zeros((n, n), dtype=np.bool_)
    for a in range(n):
        pa0 = p0[a]
        pa1 = p1[a]
        for b in range(a + 1, n):
            if start_id[a] == start_id[b] or target_id[a] == target_id[b]:
                continue
            if synchronised:
                d = synchronised_distance(pa0, pa1, p0[b], p1[b])
            else:
                d = segment_segment_distance(pa0, pa1, p0[b], p1[b])
            if d >= ds:
                adj[a, b] = True
                adj[b, a] = True
    return adj


@numba.njit(cache=True)
def motion_adjacency(tau, points, offsets, route_of, excluded, ds):
    """Dual graph of multi-vehicle routes: adjacent unless excluded or two of their motions come closer than ds.

    Motion m has breakpoints tau[offsets[m]:offsets[m + 1]] through the same rows of points (m); route_of[m]
    is its route. excluded[a, b] marks routes that share a point.
    """
    routes = excluded.shape[0]
    adj = ~excluded
    for a in range(routes):
        adj[a, a] = False
    motions = route_of.shape[0]
    for m in range(motions):
        ra = route_of[m]
        for k in range(m + 1, motions):
            rb = route_of[k]
            if ra == rb or not adj[ra, rb]:
                continue
            d = motion_distance(tau[offsets[m]:offsets[m + 1]], points[offsets[m]:offsets[m + 1]],
                                tau[offsets[k]:offsets[k + 1]], points[offsets[k]:offsets[k + 1]])
            if d < ds:
                adj[ra, rb] = False
                adj[rb, ra] = False
    return adj
