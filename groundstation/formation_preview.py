"""What the Formation panel plans and previews, without a GUI: the instance (a seeded family or a file, from
where the vehicles are or from the instance's own starts), the plan, and the plan sampled at a time (every
vehicle's position, the step under way, the closest pair) or over time (Fig. 4.18). K_E, m, s."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from formation.capt import plan_capt
from formation.instance import Instance, scattered_instance, sphere_points
from formation.plan import Plan
from formation.planner import PlannerOptions, plan_formation

PLANNERS = ("thesis", "capt")
FIGURE_SAMPLES = 600  # instants of the Fig. 4.18 plot
ON_FLOOR_M = 0.3  # m: a vehicle lower than this stands on the floor (it takes off to its start)


@dataclass(frozen=True)
class PlanRequest:
    """What the panel's fields ask for. instance_file empty: the thesis's first family (4.6.1) for the number
    of vehicles, seeded. vehicle_starts: plan from where the vehicles are (their positions replace the
    instance's starts, those on the floor's raised to takeoff_height above the floor; the targets, ds and
    fixed points stay)."""

    vehicles: int
    planner: str = "thesis"
    ds: float = 0.45  # m
    seed: int = 0
    instance_file: str = ""
    vehicle_starts: bool = False
    takeoff_height: float = 1.5  # m: the start of a vehicle on the floor, straight above it


def request_instance(request: PlanRequest, positions: np.ndarray | None = None) -> Instance:
    """The instance a request names; positions (vehicles x 3, m) are the vehicles' when vehicle_starts."""
    if request.planner not in PLANNERS:
        raise ValueError(f"planner must be one of {PLANNERS}")
    if request.instance_file.strip():
        base = Instance.load(Path(request.instance_file.strip()).expanduser())
    else:
        if request.vehicles < 1:
            raise ValueError("no vehicles to plan for")
        base = scattered_instance(request.vehicles, request.seed, ds=request.ds)
    if not request.vehicle_starts:
        return base
    positions = np.asarray(positions, float).reshape(-1, 3)
    if len(positions) != len(base.starts):
        raise ValueError(f"{len(positions)} vehicles for an instance of {len(base.starts)}")
    if not np.all(np.isfinite(positions)):
        raise ValueError("a vehicle has no position yet")
    positions = positions.copy()
    positions[positions[:, 2] < ON_FLOOR_M, 2] = request.takeoff_height
    return Instance(starts=positions, targets=base.targets, ds=base.ds, v_max=base.v_max,
                    malfunctioning=base.malfunctioning, obstacles=base.obstacles)


def make_plan(instance: Instance, planner: str) -> Plan:
    """The validated plan (raises formation.plan.PlanRefused), or CAPT's with its validator report."""
    return plan_formation(instance) if planner == "thesis" else plan_capt(instance)


def virtual_targets(instance: Instance, radius: float | None = PlannerOptions().virtual_radius) -> np.ndarray:
    """The virtual targets the thesis planner routes over (4.35): spheres of radius x ds round every fixed point."""
    if radius is None or len(instance.fixed_points) == 0:
        return np.empty((0, 3))
    return np.vstack([sphere_points(p, radius * instance.ds, instance.ds) for p in instance.fixed_points])


def positions_at(paths: list[np.ndarray], t: float) -> np.ndarray:
    """Every vehicle's position (vehicles x 3, m) at time t (s), held before and after its path."""
    return np.array([[np.interp(t, p[:, 0], p[:, 1 + a]) for a in range(3)] for p in paths])


def step_at(plan: Plan, t: float) -> int:
    """Index of the step under way at t (s): the last one started at or before t (0 before the first)."""
    starts = [s.t_start for s in plan.steps]
    return max(0, int(np.searchsorted(starts, t, side="right")) - 1) if starts else -1


def closest(points: np.ndarray) -> tuple[float, int, int]:
    """(distance m, i, j) of the closest two rows of points (at least two)."""
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    d[np.diag_indices(len(points))] = np.inf
    i, j = np.unravel_index(int(np.argmin(d)), d.shape)
    return float(d[i, j]), int(min(i, j)), int(max(i, j))


def flown_on(t: np.ndarray, flown: list[tuple[float, float]]) -> np.ndarray:
    """The least distance flown (m; formation.executor.ExecutorResult.flown: (plan time s, m) rows, plan time
    never decreasing on the way there) interpolated at the plan times t (s); NaN where it was not flown. The
    plan's return (plan times beyond t's last) is left out."""
    out = np.full(len(t), np.nan)
    rows = np.asarray(flown, float).reshape(-1, 2)
    rows = rows[rows[:, 0] <= t[-1] + 1e-9] if len(t) else rows[:0]
    if len(rows) < 2:
        return out
    inside = (t >= rows[0, 0]) & (t <= rows[-1, 0])
    out[inside] = np.interp(t[inside], rows[:, 0], rows[:, 1])
    return out


def distance_figure(paths: list[np.ndarray], vehicle: int, samples: int = FIGURE_SAMPLES
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fig. 4.18's data: (t (s), distance of `vehicle` to every other (others x samples, m), the least pairwise
    distance of all vehicles (samples, m)) on `samples` instants over the makespan. The sampled least distance
    can exceed the validator's exact one by at most v_max x the sample spacing."""
    makespan = max(float(p[-1, 0]) for p in paths)
    t = np.linspace(0.0, makespan, samples)
    xyz = np.stack([np.column_stack([np.interp(t, p[:, 0], p[:, 1 + a]) for a in range(3)]) for p in paths])
    others = [k for k in range(len(paths)) if k != vehicle]
    to_others = np.linalg.norm(xyz[others] - xyz[vehicle][None], axis=2)
    pairwise = np.linalg.norm(xyz[:, None] - xyz[None, :], axis=3)
    pairwise[np.arange(len(paths)), np.arange(len(paths))] = np.inf
    return t, to_others, pairwise.min(axis=(0, 1))
