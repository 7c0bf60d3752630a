"""Every live vehicle in the 3D view, drawn by a handful of batched scene nodes whatever the fleet's size (K_E, m,
z up): the models (body, translucent rotors, translucent red nose: one instance per vehicle each; the arms one
node of line segments), the setpoints,
the trails as one point cloud of a fixed size (changed in place), and a label per vehicle. Poses are written into arrays as telemetry brings them and sent by `draw`,
once per frame, as one update per node: 25 vehicles cost the same few messages as one. (A scene node per vehicle
part cost viser about 0.1 ms a message in Python and the browser a draw call each; 25 vehicles were 300 nodes.)

The hull node's rows are the vehicles in ascending system id (`HULL_NODE`; `quadstack bench gcs` reads the
poses the page receives from it). A label follows its vehicle at most LABEL_HZ and only once it moved
LABEL_STILL_M: labels are one node each, and a label 0.6 m above a 1 m model lagging by a centimetre is not seen.
"""

import functools
import math

import numpy as np
import viser

from groundstation.scene import ARM, ROTOR_RADIUS, TRAIL_POINTS, TRAIL_REDRAW_S, trail_colors, vehicle_color

HULL_NODE = "/fleet/hull"
ROTORS_NODE = "/fleet/rotors"
NOSE_NODE = "/fleet/nose"
ARMS_NODE = "/fleet/arms"  # line segments in the vehicles' colours, unlit: the model's outline from afar
SETPOINTS_NODE = "/fleet/setpoints"
TRAILS_NODE = "/fleet/trails"
LABEL_PREFIX = "/vehicles/"  # "/vehicles/{id}": a frame at the vehicle's position holding its label
NOSE_COLOR = (230, 60, 60)  # motor 1 at the front and the heading bar
ROTOR_OPACITY = 0.75  # rotors let the arms show through, still in the vehicle's colour
SETPOINT_RADIUS = 0.04  # m
LABEL_HEIGHT = 0.25  # m above the centre, times the model's scale
#: s: the batched nodes are made again this long after the last vehicle appeared (a fleet is heard over a second
#: or two; each making is a new mesh in every browser, and 25 in a row kept a software-rendered page busy).
ADD_SETTLE_S = 0.5
LABEL_HZ = 10.0
LABEL_STILL_M = 0.01
TRAIL_STEP_M = 0.02  # a trail point is kept every this much motion: a hovering vehicle's jitter adds none
#: m: a trail is drawn as points this wide, 2 cm apart. As 7500 line segments (25 trails) software WebGL took 0.7 s
#: of CPU a frame, against 0.4 s for the rest of the view.
TRAIL_POINT_M = 0.025


def box(dimensions, centre=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(vertices 8 x 3, faces 12 x 3, outward) of an axis-aligned box (m)."""
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return corners * np.asarray(dimensions, float) + np.asarray(centre, float), faces


def cylinder(radius: float, height: float, centre=(0.0, 0.0, 0.0), sides: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces, outward) of a closed cylinder about z (m)."""
    a = np.linspace(0.0, 2.0 * math.pi, sides, endpoint=False)
    ring = np.c_[radius * np.cos(a), radius * np.sin(a)]
    vertices = np.vstack([np.c_[ring, np.full(sides, -height / 2)], np.c_[ring, np.full(sides, height / 2)],
                          [[0.0, 0.0, -height / 2], [0.0, 0.0, height / 2]]]) + np.asarray(centre, float)
    k, k1 = np.arange(sides), (np.arange(sides) + 1) % sides
    bottom, top = 2 * sides, 2 * sides + 1
    faces = np.vstack([np.c_[k, k1, k1 + sides], np.c_[k, k1 + sides, k + sides],
                       np.c_[np.full(sides, bottom), k1, k], np.c_[np.full(sides, top), k + sides, k1 + sides]])
    return vertices, faces


def sphere(radius: float, rings: int = 6, sides: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces, outward) of a UV sphere about the origin (m)."""
    polar = np.linspace(0.0, math.pi, rings + 1)[1:-1]
    a = np.linspace(0.0, 2.0 * math.pi, sides, endpoint=False)
    body = np.array([[math.sin(p) * math.cos(b), math.sin(p) * math.sin(b), math.cos(p)] for p in polar for b in a])
    vertices = radius * np.vstack([[[0.0, 0.0, 1.0]], body, [[0.0, 0.0, -1.0]]])
    south = len(vertices) - 1
    faces = [[0, 1 + k, 1 + (k + 1) % sides] for k in range(sides)]
    for r in range(rings - 2):
        for k in range(sides):
            a0, a1 = 1 + r * sides + k, 1 + r * sides + (k + 1) % sides
            faces += [[a0, a0 + sides, a1], [a1, a0 + sides, a1 + sides]]
    last = 1 + (rings - 2) * sides
    faces += [[south, last + (k + 1) % sides, last + k] for k in range(sides)]
    return vertices, np.array(faces)


def merged(*meshes) -> tuple[np.ndarray, np.ndarray]:
    """One mesh (vertices, faces) of several."""
    offsets = np.cumsum([0] + [len(v) for v, _ in meshes[:-1]])
    return np.vstack([v for v, _ in meshes]), np.vstack([f + o for (_, f), o in zip(meshes, offsets)])


ROTORS = ((ARM, 0.0), (0.0, -ARM), (-ARM, 0.0), (0.0, ARM))  # m, FLU: motor 1 at the front
HULL_MESH = box((0.12, 0.12, 0.05))
ARMS = np.array([[[-ARM, 0, 0], [ARM, 0, 0]], [[0, -ARM, 0], [0, ARM, 0]]])  # m, FLU: motor axes
ROTORS_MESH = merged(*(cylinder(ROTOR_RADIUS, 0.012, (x, y, 0.03)) for x, y in ROTORS[1:]))
NOSE_MESH = merged(cylinder(ROTOR_RADIUS, 0.012, (*ROTORS[0], 0.03)), box((0.12, 0.03, 0.03), (0.14, 0.0, 0.03)))
SETPOINT_MESH = sphere(SETPOINT_RADIUS)
_trail_colors = functools.lru_cache(maxsize=4096)(trail_colors)  # a full trail's colours never change


class FleetView:
    """The live vehicles in the scene. `add`, `set_pose`, `set_label`, `show_setpoint` and `set_scale` only
    change arrays; `draw` sends what changed (call it once per frame, in the server's atomic block)."""

    def __init__(self, scene: viser.SceneApi, scale: float = 1.0):
        self.scene = scene
        self.scale = float(scale)
        self.system_ids: list[int] = []  # ascending: the rows of every batched node
        self.positions = np.zeros((0, 3))  # m, K_E; NaN until a pose arrives (the vehicle is not drawn)
        self.wxyzs = np.zeros((0, 4))  # FLU in K_E
        self.setpoints = np.zeros((0, 3))  # m, K_E; NaN: none
        self.labels: dict[int, str] = {}
        self.trails: dict[int, list[np.ndarray]] = {}
        self._anchors: dict[int, viser.FrameHandle] = {}
        self._label_handles: dict[int, viser.LabelHandle] = {}
        self._label_drawn = np.zeros((0, 3))  # m: where each row's label was last placed (NaN: not yet)
        self._label_texts: dict[int, str] = {}  # the text each label shows
        self._scales_sent: np.ndarray | None = None
        self._next_labels_s = -math.inf
        self._trails_drawn_s = -math.inf
        self._nodes: dict[str, viser.SceneNodeHandle] = {}
        self._pose_dirty = self._setpoints_dirty = self._trails_dirty = False
        self._added, self._make_at_s = False, -math.inf

    def row(self, system_id: int) -> int:
        return self.system_ids.index(system_id)

    def add(self, system_id: int) -> None:
        """A new vehicle (not drawn until its first pose); the batched nodes are made again for the new count."""
        if system_id in self.system_ids:
            return
        k = int(np.searchsorted(self.system_ids, system_id))
        self.system_ids.insert(k, system_id)
        self.positions = np.insert(self.positions, k, np.nan, axis=0)
        self.wxyzs = np.insert(self.wxyzs, k, (1.0, 0.0, 0.0, 0.0), axis=0)
        self.setpoints = np.insert(self.setpoints, k, np.nan, axis=0)
        self._label_drawn = np.insert(self._label_drawn, k, np.nan, axis=0)
        self.labels[system_id] = self._label_texts[system_id] = f"#{system_id}"
        self.trails[system_id] = []
        anchor = self.scene.add_frame(f"{LABEL_PREFIX}{system_id}", show_axes=False, visible=False)
        self._anchors[system_id] = anchor
        self._label_handles[system_id] = self.scene.add_label(f"{LABEL_PREFIX}{system_id}/label", f"#{system_id}",
                                                              position=(0.0, 0.0, LABEL_HEIGHT * self.scale))
        self._nodes, self._added = {}, True

    def set_pose(self, system_id: int, position, quaternion) -> None:
        """The vehicle's pose (K_E, m; quaternion w, x, y, z of FLU in ENU); a non-finite position is ignored."""
        position = np.asarray(position, float)
        if not np.all(np.isfinite(position)):
            return
        k = self.row(system_id)
        self.positions[k], self.wxyzs[k] = position, quaternion
        self._pose_dirty = True
        trail = self.trails[system_id]
        if not trail or np.linalg.norm(position - trail[-1]) > TRAIL_STEP_M:
            trail.append(position.copy())
            del trail[:-TRAIL_POINTS]
            self._trails_dirty = True

    def moved(self, system_id: int, position, quaternion, metres: float, degrees: float) -> bool:
        """Whether a pose (K_E, m; w, x, y, z) is farther than metres or degrees from the one drawn (or none is)."""
        k = self.row(system_id)
        drawn_p, drawn_q = self.positions[k], self.wxyzs[k]
        if not np.all(np.isfinite(drawn_p)):
            return True
        turned = 2.0 * math.degrees(math.acos(min(1.0, abs(float(np.dot(drawn_q, quaternion))))))
        return bool(np.linalg.norm(np.asarray(position, float) - drawn_p) > metres or turned > degrees)

    def set_label(self, system_id: int, text: str) -> None:
        self.labels[system_id] = text

    def show_setpoint(self, system_id: int, position) -> None:
        """The reference the vehicle tracks (K_E, m), or None."""
        k = self.row(system_id)
        new = np.full(3, np.nan) if position is None else np.asarray(position, float)
        if not np.array_equal(new, self.setpoints[k], equal_nan=True):
            self.setpoints[k] = new
            self._setpoints_dirty = True

    def set_scale(self, scale: float) -> None:
        """Draw the models `scale` times their true size (trails and setpoints keep theirs); labels stay above."""
        self.scale = float(scale)
        for handle in self._label_handles.values():
            handle.position = (0.0, 0.0, LABEL_HEIGHT * self.scale)

    # ----- drawing -----
    def _scales(self) -> np.ndarray:
        return np.where(np.all(np.isfinite(self.positions), axis=1), self.scale, 0.0).astype(np.float32)

    def _setpoint_rows(self) -> tuple[np.ndarray, np.ndarray]:
        shown = np.all(np.isfinite(self.setpoints), axis=1)
        return np.where(shown[:, None], self.setpoints, 0.0).astype(np.float32), shown.astype(np.float32)

    def _make_nodes(self) -> None:
        n = len(self.system_ids)
        positions = np.nan_to_num(self.positions).astype(np.float32)
        wxyzs = self.wxyzs.astype(np.float32)
        colors = np.array([vehicle_color(s) for s in self.system_ids], np.uint8)
        self._scales_sent = self._scales()
        common = dict(batched_scales=self._scales_sent, flat_shading=True, lod="off", cast_shadow=False,
                      receive_shadow=False)
        self._nodes = {
            HULL_NODE: self.scene.add_batched_meshes_simple(HULL_NODE, *HULL_MESH, wxyzs, positions,
                                                            batched_colors=colors, **common),
            ROTORS_NODE: self.scene.add_batched_meshes_simple(ROTORS_NODE, *ROTORS_MESH, wxyzs, positions,
                                                              batched_colors=colors, opacity=ROTOR_OPACITY, **common),
            NOSE_NODE: self.scene.add_batched_meshes_simple(NOSE_NODE, *NOSE_MESH, wxyzs, positions,
                                                            batched_colors=NOSE_COLOR, opacity=ROTOR_OPACITY,
                                                            **common),
        }
        arm_rgb = np.repeat(colors, 4, axis=0).reshape(-1, 2, 3)
        self._nodes[ARMS_NODE] = self.scene.add_line_segments(ARMS_NODE, self._arm_segments(), arm_rgb,
                                                              thickness=0.025)
        points, trail_rgb = self._trail_arrays()
        self._nodes[TRAILS_NODE] = self.scene.add_point_cloud(TRAILS_NODE, points, trail_rgb, point_size=TRAIL_POINT_M,
                                                              point_shape="circle", point_shading="flat")
        setpoints, shown = self._setpoint_rows()
        self._nodes[SETPOINTS_NODE] = self.scene.add_batched_meshes_simple(
            SETPOINTS_NODE, *SETPOINT_MESH, np.tile(np.float32([1, 0, 0, 0]), (n, 1)), setpoints,
            batched_scales=shown, batched_colors=colors, opacity=0.5, lod="off", cast_shadow=False,
            receive_shadow=False)
        self._pose_dirty = self._setpoints_dirty = False

    def draw(self, now_s: float) -> None:
        """Send what changed since the last call: poses and scales (one update per node), setpoints, labels
        (at most LABEL_HZ), trails (at most every TRAIL_REDRAW_S, all in one node); now_s paces them (s)."""
        if not self.system_ids:
            return
        if not self._nodes:
            if self._added:  # vehicles still appearing: the nodes are made once they stop
                self._added, self._make_at_s = False, now_s + ADD_SETTLE_S
            if now_s < self._make_at_s:
                return
            self._make_nodes()
        models = [self._nodes[name] for name in (HULL_NODE, ROTORS_NODE, NOSE_NODE)]
        scales = self._scales()  # a vehicle's first pose shows it
        if self._pose_dirty or not np.array_equal(scales, self._scales_sent):
            self._nodes[ARMS_NODE].points = self._arm_segments()
        if self._pose_dirty:
            self._pose_dirty = False
            positions = np.nan_to_num(self.positions).astype(np.float32)
            wxyzs = self.wxyzs.astype(np.float32)
            for node in models:
                node.batched_positions = positions
                node.batched_wxyzs = wxyzs
        if not np.array_equal(scales, self._scales_sent):
            self._scales_sent = scales
            for node in models:
                node.batched_scales = scales
        if self._setpoints_dirty:
            self._setpoints_dirty = False
            setpoints, shown = self._setpoint_rows()
            self._nodes[SETPOINTS_NODE].batched_positions = setpoints
            self._nodes[SETPOINTS_NODE].batched_scales = shown
        if now_s >= self._next_labels_s:
            self._next_labels_s = now_s + 1.0 / LABEL_HZ
            self._draw_labels()
        if self._trails_dirty and now_s - self._trails_drawn_s >= TRAIL_REDRAW_S:
            self._trails_drawn_s, self._trails_dirty = now_s, False
            self._draw_trails()

    def _draw_labels(self) -> None:
        """Move the labels of the vehicles that moved LABEL_STILL_M since theirs was placed; new texts."""
        offset = np.linalg.norm(self.positions - self._label_drawn, axis=1)
        shown = np.all(np.isfinite(self.positions), axis=1)
        for k in np.flatnonzero(shown & ~(offset <= LABEL_STILL_M)):  # NaN offset: never placed
            anchor = self._anchors[self.system_ids[k]]
            self._label_drawn[k] = self.positions[k]
            anchor.position = tuple(self.positions[k])
            if not anchor.visible:
                anchor.visible = True
        for sid, text in self.labels.items():
            if self._label_texts[sid] != text:
                self._label_texts[sid] = self._label_handles[sid].text = text

    def _arm_segments(self) -> np.ndarray:
        """Every drawn vehicle's two arms (rows x 2, 2, 3; m, K_E) at its pose and scale; a vehicle not drawn has
        its arms at a point below the floor's centre."""
        w, x, y, z = self.wxyzs.T
        rotations = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                              2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                              2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1).reshape(-1, 3, 3)
        drawn = np.all(np.isfinite(self.positions), axis=1)
        origin = np.where(drawn[:, None], self.positions, (0.0, 0.0, -0.05))
        local = ARMS * self.scale
        arms = origin[:, None, None, :] + np.einsum("nij,akj->naki", rotations, local) * drawn[:, None, None, None]
        return arms.reshape(-1, 2, 3).astype(np.float32)

    def _trail_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Every vehicle's trail as TRAIL_POINTS points (rows x TRAIL_POINTS, 3; m, K_E) and their colours, newest
        last: a trail not yet that long repeats its oldest point, and an empty one is a point inside its vehicle
        (below the floor's centre before any pose). The node keeps its shape, so it is changed in place."""
        points = np.zeros((len(self.system_ids), TRAIL_POINTS, 3), np.float32)
        colors = np.zeros(points.shape, np.uint8)
        for k, sid in enumerate(self.system_ids):
            trail = self.trails[sid]
            if trail:
                n = len(trail)
                points[k, TRAIL_POINTS - n:] = trail
                colors[k, TRAIL_POINTS - n:] = _trail_colors(sid, n)[:, 0]
                points[k, :TRAIL_POINTS - n], colors[k, :TRAIL_POINTS - n] = trail[0], colors[k, TRAIL_POINTS - n]
            else:
                points[k] = self.positions[k] if np.all(np.isfinite(self.positions[k])) else (0.0, 0.0, -0.05)
        return points.reshape(-1, 3), colors.reshape(-1, 3)

    def _draw_trails(self) -> None:
        points, colors = self._trail_arrays()
        trails = self._nodes[TRAILS_NODE]
        trails.points = points
        trails.colors = colors
