"""The 3D view: the room, the positioning system's sensor units, a replayed vehicle as a quadrotor model with
its label, fading trail and setpoint, each vehicle's mission and the mission being edited. Z up, world frame
K_E (ENU) as the thesis draws it. (The live fleet: groundstation.fleet_view.)
"""

import math

import numpy as np
import viser

from frames import room

ROOM = room.SIZE_M  # m (frames/room.py)
SENSOR_UNITS = [tuple(c.tolist()) for c, _ in room.unit_poses()]  # m, K_E
ROOM_CENTRE = np.array(room.CENTRE_M)
#: Table 3.2: an 8.64 cm high panel 6.1 cm from the phototransistor sees 2 atan(4.32 / 6.1) = 70.6 deg.
UNIT_VERTICAL_FOV = 2.0 * math.atan(4.32 / 6.1)
ARM = 0.23  # m, motor axes from the centre (Table 2.6)
ROTOR_RADIUS = 0.11
TRAIL_POINTS = 300  # kept every >= 1 cm of motion
TRAIL_REDRAW_S = 0.2  # s: a trail node is resent whole, so at most 5 times a second
PLAN_COLOR = (200, 40, 160)  # the plan being edited: magenta, apart from every vehicle colour
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def vehicle_color(system_id: int) -> tuple[int, int, int]:
    return PALETTE[(system_id - 1) % len(PALETTE)]


def look_at_quaternion(direction) -> np.ndarray:
    """(w, x, y, z) turning +z onto `direction` (viser's camera frustums look along +z)."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s, c = np.linalg.norm(axis), float(z @ d)
    if s < 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    angle = math.atan2(s, c)
    axis /= s
    return np.array([math.cos(angle / 2), *(axis * math.sin(angle / 2))])


class VehicleModel:
    """One vehicle of a replay in the scene, a node per part (the live view draws its fleet with
    groundstation.fleet_view); `move` places it, `set_trail` draws the path behind it."""

    def __init__(self, scene: viser.SceneApi, system_id: int):
        self.scene, self.system_id = scene, system_id
        color = vehicle_color(system_id)
        root = f"/vehicles/{system_id}"
        self.frame = scene.add_frame(root, show_axes=False)
        arms = np.array([[[-ARM, 0, 0], [ARM, 0, 0]], [[0, -ARM, 0], [0, ARM, 0]]])
        scene.add_line_segments(f"{root}/arms", arms, color, thickness=0.025)
        for k, (x, y) in enumerate(((ARM, 0), (0, -ARM), (-ARM, 0), (0, ARM))):
            rotor_color = (230, 60, 60) if k == 0 else color  # motor 1 at the front is red
            scene.add_cylinder(f"{root}/rotor{k + 1}", radius=ROTOR_RADIUS, height=0.012, color=rotor_color,
                               opacity=0.6, position=(x, y, 0.03))
        scene.add_box(f"{root}/body", color=color, dimensions=(0.12, 0.12, 0.05))
        scene.add_box(f"{root}/heading", color=(230, 60, 60), dimensions=(0.12, 0.03, 0.03), position=(0.14, 0, 0.03))
        self.label = scene.add_label(f"{root}/label", f"#{system_id}", position=(0, 0, 0.25))
        self.setpoint = scene.add_icosphere(f"/setpoints/{system_id}", radius=0.04, color=color, opacity=0.5,
                                            visible=False)
        self.trail_handle = None
        self.trail: list[np.ndarray] = []

    def move(self, position, quaternion, label: str) -> None:
        """Pose and label only (K_E, m; quaternion w, x, y, z of FLU in ENU)."""
        self.frame.position = tuple(position)
        self.frame.wxyz = tuple(quaternion)
        if self.label.text != label:
            self.label.text = label

    def set_trail(self, points: np.ndarray) -> None:
        """Replace the trail (K_E, m, oldest first; thinned evenly to TRAIL_POINTS): the path behind the
        replay's cursor."""
        keep = np.unique(np.linspace(0, len(points) - 1, min(len(points), TRAIL_POINTS)).round().astype(int))
        self.trail = [np.asarray(points[k], float) for k in keep] if len(points) else []
        self._draw_trail()

    def _draw_trail(self) -> None:
        if len(self.trail) < 2:
            if self.trail_handle is not None:
                self.trail_handle.remove()
                self.trail_handle = None
            return
        pts = np.array(self.trail)
        segments = np.stack([pts[:-1], pts[1:]], axis=1)
        self.trail_handle = self.scene.add_line_segments(f"/trails/{self.system_id}", segments,
                                                         trail_colors(self.system_id, len(segments)),
                                                         thickness=0.012)

    def show_setpoint(self, position) -> None:
        if position is None or not np.all(np.isfinite(position)):
            self.setpoint.visible = False
            return
        self.setpoint.position = tuple(position)
        self.setpoint.visible = True


def trail_colors(system_id: int, segments: int) -> np.ndarray:
    """Colours (segments x 2 x 3, uint8) of a trail, oldest first: older segments fade into the background."""
    fade = np.linspace(0.15, 1.0, segments)[:, None]
    base = np.array(vehicle_color(system_id), float)
    return np.repeat((255 - (255 - base) * fade).astype(np.uint8)[:, None, :], 2, axis=1)


class MissionView:
    """A vehicle's mission in the scene: its waypoints (K_E, m) joined by lines, the active one highlighted."""

    def __init__(self, scene: viser.SceneApi, system_id: int):
        self.scene, self.system_id = scene, system_id
        self.mission_handle = None
        self.active_handle = None
        self._mission_shown: tuple | None = None

    def show_mission(self, points: list, active: int) -> None:
        """Redrawn only when the mission or the active waypoint changed."""
        shown = (tuple(map(tuple, points)), active)
        if shown == self._mission_shown:
            return
        self._mission_shown = shown
        name = f"/missions/{self.system_id}"
        if len(points) >= 2:
            pts = np.array(points, float)
            self.mission_handle = self.scene.add_line_segments(f"{name}/legs", np.stack([pts[:-1], pts[1:]], axis=1),
                                                               vehicle_color(self.system_id), thickness=0.01)
        elif self.mission_handle is not None:
            self.mission_handle.remove()
            self.mission_handle = None
        if points:
            self.scene.add_point_cloud(f"{name}/points", np.array(points, float), vehicle_color(self.system_id),
                                       point_size=0.06, point_shape="circle")
        else:
            self.scene.remove_by_name(f"{name}/points")
        if 0 <= active < len(points):
            self.active_handle = self.scene.add_icosphere(f"{name}/active", radius=0.07, color=(255, 200, 0),
                                                          position=tuple(points[active]))
        elif self.active_handle is not None:
            self.active_handle.visible = False


class PlanView:
    """The mission being edited: magenta waypoints joined by lines, numbered, and a 3D handle (viser transform
    controls, translation only) on the selected waypoint that moves it."""

    def __init__(self, scene: viser.SceneApi, on_moved):
        self.scene = scene
        self.on_moved = on_moved  # (index, new K_E position) when the handle is dragged
        self.selected = -1
        self.handle = scene.add_transform_controls("/plan/handle", scale=0.5, disable_rotations=True, visible=False,
                                                   depth_test=False)
        self.handle.on_update(lambda _: self._dragged())
        self._count = 0

    def draw(self, points: list, selected: int) -> None:
        pts = np.array(points, float).reshape(-1, 3)
        if len(pts) >= 2:
            self.scene.add_line_segments("/plan/legs", np.stack([pts[:-1], pts[1:]], axis=1), PLAN_COLOR,
                                         thickness=0.012)
        else:
            self.scene.remove_by_name("/plan/legs")
        if len(pts):
            self.scene.add_point_cloud("/plan/points", pts, PLAN_COLOR, point_size=0.08, point_shape="circle")
        else:
            self.scene.remove_by_name("/plan/points")
        for k in range(len(pts), self._count):
            self.scene.remove_by_name(f"/plan/labels/{k + 1}")
        for k, p in enumerate(pts):
            self.scene.add_label(f"/plan/labels/{k + 1}", str(k + 1), position=tuple(p + (0.0, 0.0, 0.12)))
        self._count = len(pts)
        self.selected = selected
        if 0 <= selected < len(pts):
            self.handle.position = tuple(pts[selected])
            self.handle.visible = True
        else:
            self.handle.visible = False

    def _dragged(self) -> None:
        if self.selected >= 0:
            self.on_moved(self.selected, np.array(self.handle.position, float))


def add_room(scene: viser.SceneApi) -> None:
    """Floor grid, wall edges, and the four sensor units at the upper corners pointing at the centre."""
    w, d, h = ROOM
    scene.add_grid("/room/floor", width=w, height=d, cell_size=0.5, section_size=1.0, plane="xy")
    corners = np.array([[sx * w / 2, sy * d / 2] for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
    edges = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        edges += [[[*a, 0.0], [*b, 0.0]], [[*a, h], [*b, h]], [[*a, 0.0], [*a, h]]]
    scene.add_line_segments("/room/walls", np.array(edges), (150, 150, 160), thickness=0.01)
    for k, pos in enumerate(SENSOR_UNITS):
        scene.add_camera_frustum(f"/room/units/{k + 1}", fov=UNIT_VERTICAL_FOV, aspect=11.52 / 8.64, scale=0.25,
                                 color=(90, 90, 90), position=pos, wxyz=tuple(look_at_quaternion(ROOM_CENTRE - pos)))
        scene.add_label(f"/room/units/{k + 1}/label", f"unit {k + 1}", position=(0, 0, 0))
