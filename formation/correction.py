"""Correction routes: GenCorrRoute (Table 4.2), virtual targets (4.35) and the one-step schedule (4.25)-(4.34).

A correction route runs from an occupied start S to an empty target T through a chain of occupied targets
(and virtual points on spheres around malfunctioning vehicles): the vehicle at each real point of the chain
moves on to the next real point, the start vehicle to the first. All chain vehicles move during the whole step;
the start vehicle waits until the step is a fraction beta done, so that the vehicle leaving the first chain point
has passed T'_i (4.29), and arrives with the others (the one-step variant, 4.30).
"""

from dataclasses import dataclass

import numpy as np

from formation.distance import motion_distance, point_path_distance
from formation.plan import Motion

#: Kinds of the points a correction route is built from.
START, TARGET, VIRTUAL, GOAL = 0, 1, 2, 3
#: The start vehicle's delays tried, as fractions of the step; the thesis's analysis needs at most 1/2.
BETA_GRID = np.arange(16) / 16.0
#: Longest chain accepted (points), a guard on the recursion.
MAX_CHAIN = 64


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (m) of the rows of points from segment ab."""
    ab = b - a
    den = float(ab @ ab)
    s = np.zeros(len(points)) if den == 0.0 else np.clip((points - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(points - a - s[:, None] * ab, axis=1)


class ChainBuilder:
    """GenCorrRoute over one table of points (K_E, m): kinds START, TARGET, VIRTUAL and the route's GOAL.

    fixed: points no segment may come within ds of and that never move (malfunctioning vehicles, obstacles).
    """

    def __init__(self, points: np.ndarray, kinds: np.ndarray, fixed: np.ndarray, ds: float):
        self.points = points
        self.kinds = kinds
        self.fixed = fixed
        self.ds = ds
        self.is_start = kinds == START
        self.is_virtual = kinds == VIRTUAL

    def route(self, start: int, goal: int, avoid: np.ndarray) -> list[int] | None:
        """GenCorrRoute(S, T, S_a, T_a, ds) with S_a and T_a the rows marked in avoid: the chain of rows, or None.

        The chain must not repeat a row, and each of its real points (where a vehicle hands over) must be closer
        to T than the one before (4.4.1); virtual points, which only bend a vehicle's path, are exempt.
        """
        chain = self._generate(start, goal, avoid.copy(), 0)
        if chain is None or len(set(chain)) != len(chain):
            return None
        real = [row for row in chain if not self.is_virtual[row]]
        to_goal = np.linalg.norm(self.points[real] - self.points[goal], axis=1)
        if np.any(np.diff(to_goal) >= 0.0):
            return None
        return chain

    def _generate(self, s: int, t: int, avoid: np.ndarray, depth: int) -> list[int] | None:
        if depth > MAX_CHAIN:
            return None
        ps, pt = self.points[s], self.points[t]
        ds = self.ds
        # Lines 2-4: T is trapped when more than one of {S} and S_a is within ds of it.
        near_t = np.linalg.norm(self.points - pt, axis=1) <= ds
        trapped = int(np.count_nonzero(near_t & avoid & self.is_start)) + int(near_t[s] and not
                                                                             (avoid[s] and self.is_start[s]))
        if trapped > 1:
            return None
        # Line 5. Virtual points hold no vehicle: they count only where the segment comes within ds of a fixed
        # point, as the detour around it; then (4.35) ignores those nearer T than |ST| / sqrt(2).
        candidates = avoid.copy()
        candidates[s] = candidates[t] = False
        blocked = len(self.fixed) > 0 and float(np.min(_segment_distances(self.fixed, ps, pt))) < ds
        if blocked:
            too_near = np.sum((self.points - pt) ** 2, axis=1) < 0.5 * float(np.sum((ps - pt) ** 2))
            candidates &= ~(self.is_virtual & too_near)
        else:
            candidates &= ~self.is_virtual
        rows = np.flatnonzero(candidates)
        dist = _segment_distances(self.points[rows], ps, pt)
        conflicting = dist < ds
        if not np.any(conflicting):
            return None if blocked else [s, t]
        # Line 9: the conflicting point nearest the segment; lines 10-12: a start there means EMPTY.
        nearest = rows[conflicting][int(np.argmin(dist[conflicting]))]
        if self.is_start[nearest]:
            return None
        avoid[nearest] = False
        first = self._generate(s, nearest, avoid.copy(), depth + 1)
        if first is None:
            return None
        second = self._generate(nearest, t, avoid.copy(), depth + 1)
        if second is None:
            return None
        return first + second[1:]


@dataclass(frozen=True)
class CorrectionRoute:
    """A correction route ready to fly: its chain of points (m), its real rows, motions and the start's delay."""

    chain: np.ndarray               # points from S to T (k x 3, m), virtual points included
    real_rows: tuple[int, ...]      # table rows of the start, the occupied targets used and the goal
    motions: list[Motion]
    beta: float                     # the start vehicle waits for this fraction of the step


def _arc_motion(vehicle: int, points: np.ndarray, begin: float) -> Motion:
    """Constant-speed motion along the polyline points, from normalised time begin to 1."""
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    total = float(np.sum(lengths))
    share = np.concatenate([[0.0], np.cumsum(lengths)]) / total if total > 0 else np.linspace(0, 1, len(points))
    tau = begin + (1.0 - begin) * share
    if begin > 0.0:
        return Motion(vehicle, np.concatenate([[0.0], tau]), np.vstack([points[:1], points]))
    return Motion(vehicle, tau, points)


def _motions_apart(a: Motion, b: Motion, ds: float) -> bool:
    return motion_distance(a.tau, a.points, b.tau, b.points) >= ds


def schedule_route(chain: list[int], builder: ChainBuilder, occupant: np.ndarray, standing: np.ndarray,
                   standing_vehicle: np.ndarray) -> CorrectionRoute | None:
    """Motions for a chain of table rows: the vehicle at each real row moves to the next real row.

    occupant[row] is the vehicle at a START or TARGET row. standing (m) are the positions of every vehicle and
    fixed point that might stand still during the step, standing_vehicle their vehicles (-1 for fixed points):
    every motion keeps ds from those not in this route. The chain vehicles' motions must keep ds from each
    other; the start vehicle's delay is the least that keeps it ds from all of them: `one_step_fraction`'s when
    the first two legs are straight, else the least of BETA_GRID. None if none.
    """
    ds = builder.ds
    real = [k for k, row in enumerate(chain) if builder.kinds[row] != VIRTUAL]
    points = builder.points[chain]
    groups = [(real[g], real[g + 1]) for g in range(len(real) - 1)]
    movers = [int(occupant[chain[a]]) for a, _ in groups]
    chain_motions = [_arc_motion(movers[g], points[a:b + 1], 0.0) for g, (a, b) in enumerate(groups) if g > 0]
    moving = set(movers)
    others = np.array([v not in moving for v in standing_vehicle], dtype=bool)
    for motion in chain_motions:
        if any(point_path_distance(p, motion.points) < ds for p in standing[others]):
            return None
    for i in range(len(chain_motions)):
        for j in range(i + 1, len(chain_motions)):
            if not _motions_apart(chain_motions[i], chain_motions[j], ds):
                return None
    a, b = groups[0]
    first_points = points[a:b + 1]
    if any(point_path_distance(p, first_points) < ds for p in standing[others]):
        return None
    delays = list(BETA_GRID) if chain_motions else [0.0]
    if chain_motions and len(first_points) == 2 and len(chain_motions[0].points) == 2:
        # Both legs straight: (4.25)-(4.29)'s least delay for the first two vehicles goes first.
        least = one_step_fraction(first_points[0], first_points[1], chain_motions[0].points[1], ds)
        if least is None:
            return None
        delays = [least] + [d for d in delays if d > least]
    for beta in delays:
        first = _arc_motion(movers[0], first_points, float(beta))
        if all(_motions_apart(first, m, ds) for m in chain_motions):
            return CorrectionRoute(points, tuple(chain[k] for k in real), [first, *chain_motions], float(beta))
    return None


def one_step_fraction(start: np.ndarray, first: np.ndarray, target: np.ndarray, ds: float,
                      resolution: int = 4096) -> float | None:
    """The least beta in [0, 1] for (4.25)-(4.29): the start vehicle S -> T_i waits while the vehicle T_i -> T
    covers beta of its way (to T'_i), then both move and arrive together, never closer than ds (m).

    While S waits, the other sweeps segment [T_i, T'_i]; with X = S + (T - T_i), their relative position while
    both move runs along segment [T'_i, X] (4.25). Both must stay ds from S. beta is searched on a grid of
    resolution + 1 values; None when no value is safe.
    """
    beta = np.linspace(0.0, 1.0, resolution + 1)
    via = first + beta[:, None] * (target - first)
    x = start + (target - first)
    waiting = _segments_point_distance(start, np.broadcast_to(first, via.shape), via)
    moving = _segments_point_distance(start, via, np.broadcast_to(x, via.shape))
    safe = np.flatnonzero((waiting >= ds) & (moving >= ds))
    return float(beta[safe[0]]) if len(safe) else None


def _segments_point_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (m) of point p from each segment a[k] b[k]."""
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    s = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.where(den > 0, den, 1.0), 0.0, 1.0)
    return np.linalg.norm(p - a - s[:, None] * ab, axis=1)
