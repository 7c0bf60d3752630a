"""A formation-change plan: steps of simultaneous motions, and every vehicle's path on one clock.

A step's motions all start at its t_start and end at t_start + duration; each motion is piecewise linear in the
step's normalised time tau in [0, 1] (K_E, m). A vehicle's path is its breakpoints (t, x, y, z) in s and m from
t = 0 to the makespan; between breakpoints it moves in a straight line at constant speed.
"""

from dataclasses import dataclass, field

import numpy as np

from formation.instance import Instance


@dataclass(frozen=True)
class Motion:
    """One vehicle's motion in a step: breakpoints at normalised times tau (k,) through points (k x 3, m)."""

    vehicle: int
    tau: np.ndarray
    points: np.ndarray

    @property
    def length(self) -> float:
        """Path length (m)."""
        return float(np.sum(np.linalg.norm(np.diff(self.points, axis=0), axis=1)))

    @property
    def moving_fraction(self) -> float:
        """The share of the step's time during which the vehicle moves."""
        return float(self.tau[-1] - self.tau[0])


@dataclass
class Step:
    """One step of Table 4.1 with Table 4.4's statistics (times in s)."""

    phase: str                      # "direct", "correction" or "trapped"
    index: int                      # 1-based within its phase
    t_start: float
    duration: float
    motions: list[Motion]
    routes: list[np.ndarray]        # each selected route's chain of points (k x 3, m), start to target
    candidates: int                 # vertices of the dual graph
    adjacency_s: float              # t_A(G_d): candidate routes and the dual graph's adjacency
    clique_s: float                 # t_MC: the clique search
    clique_nodes: int
    clique_limited: bool
    graph: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0), dtype=bool))
    lengths: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))  # each candidate's length (m)
    groups: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 0), dtype=np.int64))  # start, target

    @property
    def clique_size(self) -> int:
        """|MC|: routes taken in this step."""
        return len(self.routes)

    def row(self) -> dict:
        """The step as one row of Table 4.4."""
        return {"phase": self.phase, "step": self.index, "adjacency_s": self.adjacency_s, "clique_s": self.clique_s,
                "clique_size": self.clique_size, "candidates": self.candidates, "duration_s": self.duration,
                "clique_limited": self.clique_limited}


@dataclass
class Plan:
    """Steps from the instance's starts to its targets; assignment[i] is vehicle i's target (-1: malfunctioning)."""

    instance: Instance
    steps: list[Step]
    assignment: np.ndarray
    planner: str
    planning_s: float = 0.0         # the phases, validation excluded
    validation: object = None       # the validator's report (`formation.validate.Report`)
    validation_s: float = 0.0

    @property
    def makespan(self) -> float:
        """Time (s) from the first step's start to the last step's end."""
        return self.steps[-1].t_start + self.steps[-1].duration if self.steps else 0.0

    @property
    def path_length(self) -> float:
        """Sum of every vehicle's path length (m)."""
        return float(sum(m.length for s in self.steps for m in s.motions))

    def paths(self) -> list[np.ndarray]:
        """Every vehicle's path as breakpoints (k x 4: t in s, x, y, z in m) on one clock, 0 to the makespan."""
        starts = self.instance.starts
        rows: list[list[np.ndarray]] = [[np.array([0.0, *p])] for p in starts]
        for step in self.steps:
            for motion in step.motions:
                times = step.t_start + motion.tau * step.duration
                for t, p in zip(times, motion.points):
                    if t > rows[motion.vehicle][-1][0] or not np.array_equal(p, rows[motion.vehicle][-1][1:]):
                        rows[motion.vehicle].append(np.array([t, *p]))
        end = self.makespan
        for row in rows:
            if row[-1][0] < end:
                row.append(np.array([end, *row[-1][1:]]))
        return [np.array(r) for r in rows]

    @property
    def squared_path_length(self) -> float:
        """Sum over vehicles of the squared distance from start to final position (m^2), CAPT's objective."""
        paths = self.paths()
        return float(sum(np.sum((p[-1, 1:] - p[0, 1:]) ** 2) for p in paths))

    def summary(self) -> dict:
        """The plan's one JSON line: Table 4.4's rows, makespan, path length, the validator's minimum distance."""
        report = self.validation
        return {"planner": self.planner, "vehicles": len(self.instance.starts),
                "malfunctioning": len(self.instance.malfunctioning), "ds_m": self.instance.ds,
                "steps": [s.row() for s in self.steps], "step_count": len(self.steps),
                "makespan_s": self.makespan, "path_length_m": self.path_length,
                "squared_path_length_m2": self.squared_path_length,
                "min_distance_m": None if report is None else report.min_distance_m,
                "min_distance_pair": None if report is None else report.pair,
                "max_speed_mps": None if report is None else report.max_speed_mps,
                "all_reached": None if report is None else report.all_reached,
                "safe": None if report is None else report.ok,
                "planning_s": self.planning_s, "validation_s": self.validation_s}

    def to_json(self) -> dict:
        """The plan itself: the instance, the assignment, the steps and every vehicle's path (t, x, y, z)."""
        return {"planner": self.planner, "instance": self.instance.to_json(),
                "assignment": [int(a) for a in self.assignment], "makespan_s": self.makespan,
                "steps": [{**s.row(), "t_start_s": s.t_start,
                           "motions": [{"vehicle": m.vehicle, "tau": m.tau.tolist(), "points": m.points.tolist()}
                                       for m in s.motions]} for s in self.steps],
                "paths": [p.tolist() for p in self.paths()]}


class PlanRefused(Exception):
    """The planner found no plan it can prove safe: reason says why, pair names the offending vehicles if any."""

    def __init__(self, reason: str, pair: tuple[int, int] | None = None):
        super().__init__(reason)
        self.reason = reason
        self.pair = pair
