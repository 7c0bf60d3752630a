"""The thesis's figures 4.14-4.19 of a plan, as PNG files.

Per step (Figs. 4.14-4.17, 4.19): left, the paths of the vehicles that move (starts red crosses, targets blue
circles; correction routes with a dashed arrow from start to end, malfunctioning vehicles black crosses,
virtual targets green crosses); right, the dual graph's adjacency as drawn and sorted by degree, with its
nonzero count. Fig. 4.18: one vehicle's distance to every other over time, the ds line and the step
boundaries; and, for a flight, the least distance of any two vehicles as planned and as flown. Drawn on `matplotlib.figure.Figure` with the Agg canvas: no pyplot state, no display.
"""

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from formation.instance import sphere_points
from formation.plan import Plan

DPI = 110


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    return path


def _step_figure(plan: Plan, k: int, virtual: np.ndarray) -> Figure:
    step = plan.steps[k]
    inst = plan.instance
    fig = Figure(figsize=(13.0, 5.0))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    for motion in step.motions:
        start, end = motion.points[0], motion.points[-1]
        ax.plot(*motion.points.T, color="tab:gray", lw=1.0)
        ax.scatter(*start, marker="x", color="tab:red", s=30)
        ax.scatter(*end, marker="o", facecolors="none", edgecolors="tab:blue", s=30)
        ax.text(*start, f" {motion.vehicle}", fontsize=6)
    if step.phase == "correction":
        for route in step.routes:
            ax.quiver(*route[0], *(route[-1] - route[0]), color="k", lw=0.8, linestyle="--", arrow_length_ratio=0.08)
    if len(inst.fixed_points):
        ax.scatter(*inst.fixed_points.T, marker="x", color="k", s=50)
        if step.phase == "correction" and len(virtual):
            ax.scatter(*virtual.T, marker="x", color="tab:green", s=8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"{step.phase} step {step.index}: {step.clique_size} routes")
    graph = step.graph
    for col, (title, matrix) in enumerate((("G(M)", graph), ("G(M), sorted by degree", _degree_sorted(graph)))):
        axg = fig.add_subplot(1, 3, 2 + col)
        if matrix.size:
            axg.spy(matrix, markersize=1.0)
        axg.set_title(f"{title}, nz = {int(np.count_nonzero(graph))}", fontsize=9)
    fig.tight_layout()
    return fig


def _degree_sorted(graph: np.ndarray) -> np.ndarray:
    order = np.argsort(-graph.sum(axis=1), kind="stable")
    return graph[np.ix_(order, order)]


def _distance_figure(plan: Plan, vehicle: int) -> Figure:
    paths = plan.paths()
    clock = np.linspace(0.0, plan.makespan, 2000)
    mine = np.column_stack([np.interp(clock, paths[vehicle][:, 0], paths[vehicle][:, 1 + a]) for a in range(3)])
    fig = Figure(figsize=(8.0, 5.0))
    ax = fig.add_subplot(1, 1, 1)
    for other, path in enumerate(paths):
        if other == vehicle:
            continue
        theirs = np.column_stack([np.interp(clock, path[:, 0], path[:, 1 + a]) for a in range(3)])
        ax.plot(clock, np.linalg.norm(theirs - mine, axis=1), lw=0.7)
    ax.axhline(plan.instance.ds, color="k", lw=1.2, label=f"ds = {plan.instance.ds} m")
    for step in plan.steps[1:]:
        ax.axvline(step.t_start, color="tab:gray", ls="--", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"distance from vehicle {vehicle} [m]")
    ax.legend(loc="upper right")
    return fig


def least_distances(paths: list[np.ndarray], times: np.ndarray) -> np.ndarray:
    """The least distance (m) of any two vehicles on paths (k x 4 breakpoints) at each of times (s)."""
    xyz = np.stack([np.column_stack([np.interp(times, p[:, 0], p[:, 1 + a]) for a in range(3)]) for p in paths])
    i, j = np.triu_indices(len(paths), 1)
    return np.linalg.norm(xyz[i] - xyz[j], axis=2).min(axis=0)


def flown_distance_figure(plan: Plan, flown: np.ndarray, hold_s: float, source: str) -> Figure:
    """Fig. 4.18 of a flight: the least distance of any two vehicles over plan time as planned and as flown.

    flown: rows (plan time s, least distance m) on the clock of the plan flown there, held hold_s (s) at the
    targets and flown back (formation.setpoints.there_and_back); the way back is drawn mirrored onto the plan's
    time, where its distances are the plan's. source names what the flown distance is measured on."""
    clock = np.linspace(0.0, plan.makespan, 2000)
    fig = Figure(figsize=(8.0, 5.0))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(clock, least_distances(plan.paths(), clock), color="k", lw=1.6, label="planned")
    flown = np.asarray(flown, float).reshape(-1, 2)
    there = flown[flown[:, 0] <= plan.makespan]
    back = flown[flown[:, 0] >= plan.makespan + hold_s]
    ax.plot(there[:, 0], there[:, 1], color="tab:orange", lw=1.2, label=f"flown there ({source})")
    ax.plot(2 * plan.makespan + hold_s - back[:, 0], back[:, 1], color="tab:blue", lw=1.0, ls="--",
            label=f"flown back ({source})")
    ax.axhline(plan.instance.ds, color="tab:red", lw=1.2, label=f"ds = {plan.instance.ds} m")
    for step in plan.steps[1:]:
        ax.axvline(step.t_start, color="tab:gray", ls="--", lw=0.8)
    ax.set_xlabel("plan time [s]")
    ax.set_ylabel("least distance of two vehicles [m]")
    ax.legend(loc="upper right")
    return fig


def write_flown_distance_figure(plan: Plan, flown: np.ndarray, hold_s: float, source: str, out_dir: Path) -> Path:
    """`flown_distance_figure` as out_dir/least_distance_flown.png."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return _save(flown_distance_figure(plan, flown, hold_s, source), out_dir / "least_distance_flown.png")


def _featured_vehicle(plan: Plan) -> int:
    """A vehicle of the first correction route with a chain (as Fig. 4.18's vehicle 12), else of the last step."""
    for step in plan.steps:
        if step.phase == "correction":
            return step.motions[0].vehicle
    return plan.steps[-1].motions[0].vehicle if plan.steps else 0


def write_figures(plan: Plan, out_dir: Path, virtual_radius: float | None = 2.0, vehicle: int | None = None
                  ) -> list[Path]:
    """Write the figures of plan into out_dir; virtual_radius (/ ds) draws the virtual targets it used."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    inst = plan.instance
    virtual = np.empty((0, 3))
    if virtual_radius is not None and len(inst.fixed_points):
        virtual = np.vstack([sphere_points(p, virtual_radius * inst.ds, inst.ds) for p in inst.fixed_points])
    written = []
    for k, step in enumerate(plan.steps):
        written.append(_save(_step_figure(plan, k, virtual), out_dir / f"step_{k + 1:02d}_{step.phase}_{step.index}.png"))
    chosen = _featured_vehicle(plan) if vehicle is None else vehicle
    written.append(_save(_distance_figure(plan, chosen), out_dir / f"distances_vehicle_{chosen}.png"))
    return written
