"""The independent check of a plan: it reads only the vehicles' paths and shares no code with the planner.

Every path is piecewise linear in time (breakpoints t, x, y, z in s and m). On the merged clock of all
breakpoints every vehicle moves linearly between consecutive instants, so each pair's squared distance is a
quadratic in time there; its exact minimum is taken per interval, vectorised over all pairs.
"""

from dataclasses import dataclass

import numpy as np

from formation.instance import Instance

#: Slack for rounding (m, and relative on speed).
TOLERANCE = 1e-9


@dataclass(frozen=True)
class Report:
    """What the validator found; ok only when every check holds."""

    ok: bool
    reason: str
    min_distance_m: float           # least distance between two vehicles (malfunctioning ones included)
    pair: tuple[int, int] | None    # the vehicles at min_distance_m (or at the first failure)
    at_s: float                     # when
    min_obstacle_distance_m: float  # least distance of a vehicle from an obstacle point
    max_speed_mps: float
    all_reached: bool               # every working vehicle ends at its own target


def _positions(paths: list[np.ndarray], clock: np.ndarray) -> np.ndarray:
    """Every vehicle's position (vehicles x instants x 3, m) on the clock (s), held before and after its path."""
    out = np.empty((len(paths), len(clock), 3))
    for v, path in enumerate(paths):
        for axis in range(3):
            out[v, :, axis] = np.interp(clock, path[:, 0], path[:, 1 + axis])
    return out


def _closest_approach(rel_from: np.ndarray, rel_to: np.ndarray) -> np.ndarray:
    """Least norm of rel_from + s (rel_to - rel_from) over s in [0, 1], elementwise over leading axes."""
    step = rel_to - rel_from
    a = np.sum(step * step, axis=-1)
    b = np.sum(rel_from * step, axis=-1)
    s = np.where(a > 0.0, np.clip(-b / np.where(a > 0.0, a, 1.0), 0.0, 1.0), 0.0)
    closest = rel_from + s[..., None] * step
    return np.sqrt(np.sum(closest * closest, axis=-1))


def validate(instance: Instance, paths: list[np.ndarray], assignment: np.ndarray) -> Report:
    """Check paths (one per vehicle of instance, each k x 4: t, x, y, z) against the problem of 4.4."""
    ds, v_max = instance.ds, instance.v_max
    n = len(instance.starts)
    failures = []
    if len(paths) != n:
        return Report(False, f"{len(paths)} paths for {n} vehicles", 0.0, None, 0.0, 0.0, 0.0, False)
    max_speed = 0.0
    for v, path in enumerate(paths):
        dt = np.diff(path[:, 0])
        if np.any(dt < 0.0) or path[0, 0] != 0.0:
            failures.append(f"vehicle {v}: its times do not start at 0 and increase")
            continue
        if np.linalg.norm(path[0, 1:] - instance.starts[v]) > TOLERANCE:
            failures.append(f"vehicle {v} does not begin at its start")
        dist = np.linalg.norm(np.diff(path[:, 1:], axis=0), axis=1)
        if np.any((dt == 0.0) & (dist > TOLERANCE)):
            failures.append(f"vehicle {v} jumps")
        moving = dt > 0.0
        if np.any(moving):
            max_speed = max(max_speed, float(np.max(dist[moving] / dt[moving])))
    if max_speed > v_max * (1.0 + TOLERANCE):
        failures.append(f"speed {max_speed:.6f} m/s above v_max {v_max} m/s")
    broken = set(instance.malfunctioning)
    working = [v for v in range(n) if v not in broken]
    reached = True
    chosen = [int(assignment[v]) for v in working]
    if sorted(chosen) != list(range(len(instance.targets))):
        reached = False
        failures.append("the working vehicles are not assigned one distinct target each")
    else:
        for v in working:
            if np.linalg.norm(paths[v][-1, 1:] - instance.targets[assignment[v]]) > TOLERANCE:
                reached = False
                failures.append(f"vehicle {v} does not end at its target {int(assignment[v])}")
    for v in broken:
        if np.max(np.linalg.norm(paths[v][:, 1:] - instance.starts[v], axis=1)) > TOLERANCE:
            failures.append(f"malfunctioning vehicle {v} moves")

    clock = np.unique(np.concatenate([p[:, 0] for p in paths]))
    at = _positions(paths, clock)
    i_idx, j_idx = np.triu_indices(n, 1)
    rel = at[i_idx] - at[j_idx]                                    # pairs x instants x 3
    if len(clock) > 1:
        gaps = _closest_approach(rel[:, :-1], rel[:, 1:])
    else:
        gaps = np.sqrt(np.sum(rel * rel, axis=-1))
    worst = np.unravel_index(int(np.argmin(gaps)), gaps.shape) if gaps.size else (0, 0)
    min_distance = float(gaps[worst]) if gaps.size else float("inf")
    pair = (int(i_idx[worst[0]]), int(j_idx[worst[0]])) if gaps.size else None
    at_s = float(clock[worst[1]]) if gaps.size else 0.0
    if min_distance < ds - TOLERANCE:
        failures.append(f"vehicles {pair[0]} and {pair[1]} come {min_distance:.4f} m close after t = {at_s:.3f} s, "
                        f"below ds = {ds} m")
    min_obstacle = float("inf")
    for point in instance.obstacles:
        rel_o = at - point
        d = _closest_approach(rel_o[:, :-1], rel_o[:, 1:]) if len(clock) > 1 else np.linalg.norm(rel_o, axis=-1)
        min_obstacle = min(min_obstacle, float(np.min(d)))
    if min_obstacle < ds - TOLERANCE:
        failures.append(f"a vehicle comes {min_obstacle:.4f} m close to an obstacle")
    return Report(not failures, "; ".join(failures) if failures else "ok", min_distance, pair, at_s, min_obstacle,
                  max_speed, reached)
