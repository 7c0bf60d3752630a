"""The Formation panel's layers in the 3D view (K_E, m, z up): starts (red crosses), targets (blue discs), the
routes of the step under way coloured by phase (a correction route's start joined to its end in black),
malfunctioning vehicles (black crosses) and virtual targets (green crosses), the plan's vehicles at the
preview time, and the closest pair of vehicles joined by a line with its distance, red below ds.

Every layer is one scene node made once and then changed in place (points, colours, visibility), so a
preview played at 10 Hz sends a few small updates, not new nodes."""

import numpy as np
import viser

from formation.plan import Plan
from groundstation.formation_preview import closest, positions_at, step_at

START_COLOR = (220, 30, 30)
TARGET_COLOR = (30, 90, 230)
FIXED_COLOR = (10, 10, 10)
VIRTUAL_COLOR = (20, 170, 60)
PHASE_COLORS = {"direct": (44, 160, 44), "correction": (255, 127, 14), "trapped": (148, 103, 189),
                "capt": (23, 190, 207)}
SAFE_COLOR = (40, 170, 40)
UNSAFE_COLOR = (230, 20, 20)
CROSS_M = 0.12  # half-length of a start's cross arm
NOWHERE = np.zeros((1, 2, 3))  # a hidden layer's one degenerate segment


def crosses(points: np.ndarray, half: float) -> np.ndarray:
    """Segments (3 per point x 2 x 3, m) of a 3D cross of arms `half` long at every point."""
    arms = np.eye(3) * half
    return np.concatenate([np.stack([points - a, points + a], axis=1) for a in arms]) if len(points) else NOWHERE


def polyline_segments(chains: list[np.ndarray]) -> np.ndarray:
    """Segments (k x 2 x 3) of consecutive points of every chain."""
    parts = [np.stack([c[:-1], c[1:]], axis=1) for c in chains if len(c) >= 2]
    return np.concatenate(parts) if parts else NOWHERE


class FormationLayers:
    def __init__(self, scene: viser.SceneApi):
        self.scene = scene
        root = "/formation"
        self.starts = scene.add_line_segments(f"{root}/starts", NOWHERE, START_COLOR, thickness=0.03, visible=False)
        self.targets = scene.add_point_cloud(f"{root}/targets", np.zeros((1, 3)), TARGET_COLOR, point_size=0.14,
                                             point_shape="circle", visible=False)
        self.fixed = scene.add_line_segments(f"{root}/malfunctioning", NOWHERE, FIXED_COLOR, thickness=0.05,
                                             visible=False)
        self.virtual = scene.add_line_segments(f"{root}/virtual", NOWHERE, VIRTUAL_COLOR, thickness=0.02,
                                               visible=False)
        self.routes = {phase: scene.add_line_segments(f"{root}/routes/{phase}", NOWHERE, color, thickness=0.03,
                                                      visible=False) for phase, color in PHASE_COLORS.items()}
        self.chords = scene.add_line_segments(f"{root}/routes/chords", NOWHERE, FIXED_COLOR, thickness=0.012,
                                              visible=False)
        self.vehicles = scene.add_point_cloud(f"{root}/preview", np.zeros((1, 3)), START_COLOR, point_size=0.18,
                                              point_shape="circle", visible=False)
        self.pair = scene.add_line_segments(f"{root}/closest/line", NOWHERE, SAFE_COLOR, thickness=0.05, visible=False)
        self.pair_label = scene.add_label(f"{root}/closest/label", "", visible=False)
        self._step_shown: tuple | None = None

    @staticmethod
    def _show(handle, points: np.ndarray, color) -> None:
        """New points (k x 3, or segments k x 2 x 3) for a layer, each in color (RGB, or one RGB per point)."""
        color = np.asarray(color, dtype=np.uint8)
        handle.colors = np.ascontiguousarray(np.broadcast_to(color if color.ndim == 1 or points.ndim == 2
                                                             else color[:, None, :], points.shape))
        handle.points = points
        handle.visible = True

    def draw_plan(self, plan: Plan, virtual: np.ndarray) -> None:
        """The plan's fixed layers: starts, targets, malfunctioning vehicles, virtual targets."""
        inst = plan.instance
        self._show(self.starts, crosses(inst.starts[inst.movers], CROSS_M), START_COLOR)
        self._show(self.targets, inst.targets, TARGET_COLOR)
        fixed = inst.fixed_points
        self._show(self.fixed, crosses(fixed, 2 * CROSS_M), FIXED_COLOR)
        self.fixed.visible = len(fixed) > 0
        self._show(self.virtual, crosses(virtual, CROSS_M / 2), VIRTUAL_COLOR)
        self.virtual.visible = len(virtual) > 0
        self._step_shown = None

    def show_time(self, plan: Plan, paths: list[np.ndarray], t: float, colors: np.ndarray | None) -> np.ndarray:
        """The routes of the step under way at t (s) and, given their colours (one RGB per path), the plan's
        vehicles at t; returns their positions (m)."""
        k = step_at(plan, t)
        if self._step_shown != (id(plan), k):
            self._step_shown = (id(plan), k)
            step = plan.steps[k]
            for phase, handle in self.routes.items():
                handle.visible = phase == step.phase
            self._show(self.routes[step.phase], polyline_segments([m.points for m in step.motions]),
                       PHASE_COLORS[step.phase])
            chords = [np.vstack([r[0], r[-1]]) for r in step.routes] if step.phase == "correction" else []
            self._show(self.chords, polyline_segments(chords), FIXED_COLOR)
            self.chords.visible = bool(chords)
        positions = positions_at(paths, t)
        if colors is not None:
            self._show(self.vehicles, positions, colors)
        self.vehicles.visible = colors is not None
        return positions

    def show_closest(self, positions: np.ndarray, labels: list[str], ds: float) -> tuple[float, int, int] | None:
        """Join the two closest of positions (m) and label the distance, red below ds (m)."""
        finite = np.flatnonzero(np.all(np.isfinite(positions), axis=1))
        if len(finite) < 2:
            self.pair.visible = self.pair_label.visible = False
            return None
        distance, i, j = closest(positions[finite])
        a, b = positions[finite[i]], positions[finite[j]]
        self._show(self.pair, np.array([[a, b]]), UNSAFE_COLOR if distance < ds else SAFE_COLOR)
        self.pair_label.text = f"{distance:.2f} m ({labels[finite[i]]}-{labels[finite[j]]})"
        self.pair_label.position = tuple((a + b) / 2 + np.array([0.0, 0.0, 0.15]))
        self.pair_label.visible = True
        return distance, int(finite[i]), int(finite[j])

    def clear(self) -> None:
        for handle in (self.starts, self.targets, self.fixed, self.virtual, self.chords, self.vehicles, self.pair,
                       self.pair_label, *self.routes.values()):
            handle.visible = False
        self._step_shown = None
