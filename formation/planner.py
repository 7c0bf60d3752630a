"""The formation-change planner of Table 4.1: direct routes, correction routes, trapped targets.

Every step moves a maximum clique of the dual graph of candidate routes (Table 4.3); all its vehicles start
together and stop together, the longest route at v_max. Phase 1 repeats direct steps while a feasible direct
route exists, phase 2 correction steps (GenCorrRoute, Table 4.2) while one exists, and phase 3 moves every
vehicle still at its start in one final step (Theorem 4.4.2). Targets within d'_s (4.13) of an occupied start
wait for phase 3 (4.4.2). Malfunctioning vehicles and obstacles are fixed points every motion keeps ds from;
phase 2 routes around them through virtual targets on spheres (4.35). The plan is checked by the independent
validator before it is returned; otherwise `PlanRefused` says why.
"""

import math
import time
from dataclasses import dataclass

import numpy as np

from formation.clique import bitset_from_dense, max_clique
from formation.correction import GOAL, START, TARGET, VIRTUAL, ChainBuilder, schedule_route
from formation.distance import PREMISE_C, increased_distance
from formation.instance import Instance, sphere_points
from formation.plan import Motion, Plan, PlanRefused, Step
from formation.routes import direct_adjacency, feasible_routes, motion_adjacency, spread_ranks
from formation.validate import validate


@dataclass(frozen=True)
class PlannerOptions:
    """Settings of the planner; the defaults are the thesis's (4.6.1) with a deterministic clique search."""

    routes_per_start: int = 5               # n of the preselection (L7490)
    node_budget: int = 5_000                # clique search nodes per step of phases 1-2
    trapped_node_budget: int = 1_000_000    # clique search nodes of phase 3
    clique_total_s: float = math.inf        # 4.4.4's limit on the time after the first candidate clique (s)
    clique_idle_s: float = math.inf         # 4.4.4's limit on the time without a better clique (s)
    synchronised: bool = True               # the unified distance (4.15); False: Def. 4.4.3's segment distance
    virtual_radius: float | None = 2.0      # virtual-target sphere radius / ds (4.6.2: 2); None: no virtual targets
    virtual_spacing: float = 1.0            # virtual-target spacing / ds (4.5.2)
    settle_s: float = 0.0                   # pause between steps (s)
    premise_c: float = PREMISE_C            # c of (4.10) and (4.13)
    require_premise: bool = True            # refuse an instance that violates (4.10)


class _Formation:
    """Where every vehicle is during planning: at its start, at a target, or fixed (malfunctioning)."""

    def __init__(self, instance: Instance):
        self.instance = instance
        self.position = instance.starts.copy()
        self.waiting = np.zeros(len(instance.starts), dtype=bool)
        self.waiting[instance.movers] = True
        self.target_of = np.full(len(instance.starts), -1, dtype=np.int64)
        self.occupant = np.full(len(instance.targets), -1, dtype=np.int64)
        self.fixed = instance.fixed_points

    def waiting_vehicles(self) -> np.ndarray:
        return np.flatnonzero(self.waiting)

    def empty_targets(self) -> np.ndarray:
        return np.flatnonzero(self.occupant < 0)

    def placed_vehicles(self) -> np.ndarray:
        return np.flatnonzero(self.target_of >= 0)

    def move(self, vehicle: int, target: int) -> None:
        if self.target_of[vehicle] >= 0 and self.occupant[self.target_of[vehicle]] == vehicle:
            self.occupant[self.target_of[vehicle]] = -1
        self.waiting[vehicle] = False
        self.target_of[vehicle] = target
        self.occupant[target] = vehicle
        self.position[vehicle] = self.instance.targets[target]


class ThesisPlanner:
    """Table 4.1 on one instance; `plan()` returns the validated plan or raises `PlanRefused`."""

    def __init__(self, instance: Instance, options: PlannerOptions = PlannerOptions()):
        self.instance = instance
        self.options = options
        self.state = _Formation(instance)
        self.steps: list[Step] = []
        self.clock = 0.0
        ds = instance.ds
        self.excluding_distance = increased_distance(options.premise_c, ds)
        if options.virtual_radius is None or len(self.state.fixed) == 0:
            self.virtual = np.empty((0, 3))
        else:
            self.virtual = np.vstack([sphere_points(p, options.virtual_radius * ds, options.virtual_spacing * ds)
                                      for p in self.state.fixed])

    def plan(self) -> Plan:
        started = time.perf_counter()
        if self.options.require_premise:
            violation = self.instance.premise_violation(self.options.premise_c)
            if violation is not None:
                raise PlanRefused(*violation)
        while self.state.waiting.any() and self._direct_step("direct"):
            pass
        while self.state.waiting.any() and self._correction_step():
            pass
        if self.state.waiting.any():
            self._direct_step("trapped")
            left = self.state.waiting_vehicles()
            if len(left):
                raise PlanRefused(f"phase 3: no single safe step takes vehicles {left.tolist()} to the remaining "
                                  "targets (Theorem 4.4.2 needs the premise (4.10))")
        plan = Plan(self.instance, self.steps, self.state.target_of.copy(), "thesis",
                    planning_s=time.perf_counter() - started)
        checked = time.perf_counter()
        report = validate(self.instance, plan.paths(), plan.assignment)
        plan.validation = report
        plan.validation_s = time.perf_counter() - checked
        if not report.ok:
            raise PlanRefused(f"validator: {report.reason}", report.pair)
        return plan

    def _exclusions(self, starts: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Targets within d'_s of an occupied start (4.4.2): left to phase 3."""
        if len(starts) == 0:
            return np.zeros(len(targets), dtype=bool)
        d = np.linalg.norm(self.instance.targets[targets][:, None, :] - self.state.position[starts][None], axis=2)
        return np.min(d, axis=1) <= self.excluding_distance

    def _preselect(self, starts: np.ndarray, targets: np.ndarray, allowed: np.ndarray, all_of_them: bool
                   ) -> list[np.ndarray]:
        """Per start (vehicle), its preselected targets among the allowed ones, shortest first (4.4.4)."""
        lengths = np.linalg.norm(self.instance.targets[targets][None] - self.state.position[starts][:, None], axis=2)
        order = np.argsort(np.where(allowed, lengths, np.inf), axis=1, kind="stable")
        counts = allowed.sum(axis=1)
        keep = self.options.routes_per_start
        return [targets[order[i, :counts[i]]] if all_of_them else targets[order[i, spread_ranks(counts[i], keep)]]
                for i in range(len(starts))]

    def _search(self, adjacency: np.ndarray, lengths: np.ndarray, groups: np.ndarray, budget: int):
        started = time.perf_counter()
        result = max_clique(bitset_from_dense(adjacency), lengths, route_labels(groups), budget,
                            self.options.clique_total_s, self.options.clique_idle_s)
        return result, time.perf_counter() - started

    def _direct_step(self, phase: str) -> bool:
        """One step of phase 1 ("direct") or the final step of phase 3 ("trapped"). False if no route exists."""
        inst, state, ds = self.instance, self.state, self.instance.ds
        started = time.perf_counter()
        waiting = state.waiting_vehicles()
        empty = state.empty_targets()
        trapped = phase == "trapped"
        if not trapped:
            empty = empty[~self._exclusions(waiting, empty)]
            obstacles = np.vstack([state.position, inst.obstacles])
            own = waiting
        else:
            obstacles = np.vstack([state.position[state.placed_vehicles()], state.fixed])
            own = np.full(len(waiting), -1, dtype=np.int64)
        if len(empty) == 0:
            return False
        feasible = feasible_routes(state.position[waiting], inst.targets[empty], obstacles, own.astype(np.int64), ds)
        chosen = self._preselect(waiting, empty, feasible, trapped)
        if not any(len(c) for c in chosen):
            return False
        start_id = np.repeat(waiting, [len(c) for c in chosen])
        target_id = np.concatenate(chosen)
        p0, p1 = state.position[start_id], inst.targets[target_id]
        lengths = np.linalg.norm(p1 - p0, axis=1)
        adjacency = direct_adjacency(p0, p1, start_id, target_id, ds, self.options.synchronised)
        adjacency_s = time.perf_counter() - started
        budget = self.options.trapped_node_budget if trapped else self.options.node_budget
        result, clique_s = self._search(adjacency, lengths, np.vstack([start_id, target_id]), budget)
        chosen = result.vertices
        motions = [Motion(int(start_id[r]), np.array([0.0, 1.0]), np.vstack([p0[r], p1[r]])) for r in chosen]
        self._record(phase, motions, [np.vstack([p0[r], p1[r]]) for r in chosen], len(start_id), adjacency_s,
                     clique_s, result, adjacency, lengths, np.vstack([start_id, target_id]))
        for r in chosen:
            state.move(int(start_id[r]), int(target_id[r]))
        return True

    def _correction_step(self) -> bool:
        """One step of phase 2: the largest set of compatible correction routes. False if none exists."""
        inst, state, ds = self.instance, self.state, self.instance.ds
        started = time.perf_counter()
        waiting = state.waiting_vehicles()
        empty = state.empty_targets()
        empty = empty[~self._exclusions(waiting, empty)]
        if len(empty) == 0:
            return False
        placed = state.placed_vehicles()
        points = np.vstack([state.position[waiting], state.position[placed], self.virtual, inst.targets[empty]])
        kinds = np.concatenate([np.full(len(waiting), START), np.full(len(placed), TARGET),
                                np.full(len(self.virtual), VIRTUAL), np.full(len(empty), GOAL)])
        occupant = np.concatenate([waiting, placed, np.full(len(self.virtual) + len(empty), -1)])
        target_at = np.concatenate([np.full(len(waiting), -1), state.target_of[placed],
                                    np.full(len(self.virtual), -1), empty])
        builder = ChainBuilder(points, kinds, state.fixed, ds)
        standing = np.vstack([state.position, inst.obstacles])
        standing_vehicle = np.concatenate([np.arange(len(state.position)), np.full(len(inst.obstacles), -1)])
        avoid = (kinds == START) | (kinds == TARGET) | (kinds == VIRTUAL)
        goal_row = {int(t): len(points) - len(empty) + k for k, t in enumerate(empty)}
        routes = []
        preselected = self._preselect(waiting, empty, np.ones((len(waiting), len(empty)), dtype=bool), False)
        for row, targets in enumerate(preselected):
            for target in targets:
                mask = avoid.copy()
                mask[row] = False
                chain = builder.route(row, goal_row[int(target)], mask)
                if chain is not None:
                    route = schedule_route(chain, builder, occupant, standing, standing_vehicle)
                    if route is not None:
                        routes.append(route)
        if not routes:
            return False
        count = len(routes)
        excluded = np.zeros((count, count), dtype=bool)
        for a in range(count):
            rows_a = set(routes[a].real_rows)
            for b in range(a + 1, count):
                if rows_a.intersection(routes[b].real_rows):
                    excluded[a, b] = excluded[b, a] = True
        motions = [(k, m) for k, r in enumerate(routes) for m in r.motions]
        offsets = np.cumsum([0] + [len(m.tau) for _, m in motions])
        adjacency = motion_adjacency(np.concatenate([m.tau for _, m in motions]),
                                     np.vstack([m.points for _, m in motions]), offsets,
                                     np.array([k for k, _ in motions]), excluded, ds)
        lengths = np.array([sum(m.length for m in r.motions) for r in routes])
        adjacency_s = time.perf_counter() - started
        groups = np.array([[r.real_rows[0] for r in routes], [r.real_rows[-1] for r in routes]])
        result, clique_s = self._search(adjacency, lengths, groups, self.options.node_budget)
        chosen = [routes[k] for k in result.vertices]
        self._record("correction", [m for r in chosen for m in r.motions], [r.chain for r in chosen], count,
                     adjacency_s, clique_s, result, adjacency, lengths, groups)
        for route in chosen:
            for row, nxt in zip(route.real_rows[:-1], route.real_rows[1:]):
                state.move(int(occupant[row]), int(target_at[nxt]))
        return True

    def _record(self, phase: str, motions: list[Motion], routes: list[np.ndarray], candidates: int,
                adjacency_s: float, clique_s: float, result, adjacency: np.ndarray, lengths: np.ndarray,
                groups: np.ndarray) -> None:
        v_max = self.instance.v_max
        duration = max(m.length / (m.moving_fraction * v_max) for m in motions)
        index = 1 + sum(1 for s in self.steps if s.phase == phase)
        if self.steps:
            self.clock += self.options.settle_s
        self.steps.append(Step(phase, index, self.clock, duration, motions, routes, candidates, adjacency_s,
                               clique_s, result.nodes, result.limited, adjacency, lengths, groups))
        self.clock += duration


def route_labels(groups: np.ndarray) -> np.ndarray:
    """Each row of groups (e.g. every route's start and target) relabelled 0..k-1 for the clique search."""
    return np.array([np.unique(g, return_inverse=True)[1] for g in groups]).reshape(len(groups), -1)


def plan_formation(instance: Instance, options: PlannerOptions = PlannerOptions()) -> Plan:
    """The thesis's plan for instance, validated; raises `PlanRefused` when none can be proven safe."""
    return ThesisPlanner(instance, options).plan()


def warm_up() -> float:
    """Load (or compile) every compiled kernel the planner uses, on a three-vehicle detour; returns seconds."""
    started = time.perf_counter()
    plan_formation(Instance(starts=[[0.0, 0.0, 1.0], [0.0, 0.0, 2.0], [1.5, 0.0, 1.0]],
                            targets=[[0.0, 0.0, 3.0], [1.5, 0.0, 3.0]], malfunctioning=(1,)))
    return time.perf_counter() - started
