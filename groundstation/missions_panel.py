"""The Missions tab: the plan being edited (pentagon preset, add, move by numbers or by the 3D handle,
delete), upload to and download from the selected vehicle with progress, and clear. What the vehicle holds
is drawn with its vehicle, the active item (MISSION_CURRENT) highlighted."""

import threading

import numpy as np
import viser
from pymavlink.dialects.v20 import common as M

from groundstation.mission_plan import PlanWaypoint, items_to_plan, pentagon_plan, plan_to_items
from groundstation.scene import PlanView

KINDS = ("waypoint", "takeoff", "land")
POSITION_ITEMS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND)
NEW_WAYPOINT_STEP = np.array([0.5, 0.0, 0.0])  # m, K_E: an added waypoint starts beside the selected one
FIRST_WAYPOINT = np.array([0.0, 0.0, 1.5])  # m, K_E: above the room's centre


class MissionsPanel:
    def __init__(self, gui: viser.GuiApi, scene: viser.SceneApi, app):
        self.app = app
        self.plan: list[PlanWaypoint] = []
        self.selected = -1
        self._plan_lock = threading.Lock()
        #: per vehicle: (positions of its mission's position items in K_E, their sequence numbers)
        self.vehicle_missions: dict[int, tuple[list, list[int]]] = {}
        self.view = PlanView(scene, self._moved_by_handle)
        with gui.add_folder("Plan"):
            self.preset_button = gui.add_button("Pentagon preset")
            self.preset_button.on_click(lambda _: self._set_plan(pentagon_plan()))
            self.add_button = gui.add_button("Add waypoint")
            self.add_button.on_click(lambda _: self._add())
            self.select = gui.add_dropdown("Waypoint", options=["none"], initial_value="none")
            self.select.on_update(lambda _: self._selected_from_gui())
            self.position = gui.add_vector3("Position (m)", initial_value=(0.0, 0.0, 1.5), step=0.05,
                                            hint="K_E: x east, y north, z up from the floor at the room's centre")
            self.position.on_update(self._position_edited)
            self.kind = gui.add_dropdown("Kind", options=list(KINDS), initial_value="waypoint")
            self.kind.on_update(self._kind_edited)
            self.delete_button = gui.add_button("Delete waypoint")
            self.delete_button.on_click(lambda _: self._delete())
            self.plan_md = gui.add_markdown("empty plan")
        with gui.add_folder("Vehicle"):
            self.upload_button = gui.add_button("Upload plan")
            self.upload_button.on_click(lambda _: self._upload())
            self.download_button = gui.add_button("Download mission")
            self.download_button.on_click(lambda _: self._download())
            self.clear_button = gui.add_button("Clear mission on vehicle")
            self.clear_button.on_click(lambda _: self._clear())
            self.progress = gui.add_progress_bar(0.0)
            self.status = gui.add_markdown("")

    # ----- editing -----
    def _set_plan(self, plan: list[PlanWaypoint], selected: int = 0) -> None:
        with self._plan_lock:
            self.plan = plan
            self.selected = min(selected, len(plan) - 1)
        self._plan_changed()

    def _add(self) -> None:
        with self._plan_lock:
            position = self.plan[self.selected].position + NEW_WAYPOINT_STEP if self.plan else FIRST_WAYPOINT
            index = self.selected + 1 if self.plan else 0
            self.plan.insert(index, PlanWaypoint(np.array(position, float), "waypoint"))
            self.selected = index
        self._plan_changed()

    def _delete(self) -> None:
        with self._plan_lock:
            if not 0 <= self.selected < len(self.plan):
                return
            del self.plan[self.selected]
            self.selected = min(self.selected, len(self.plan) - 1)
        self._plan_changed()

    def _selected_from_gui(self) -> None:
        value = self.select.value
        if value == "none":
            return
        index = int(value.split(":")[0]) - 1
        if index != self.selected:
            self.selected = index
            self._plan_changed()

    def _position_edited(self, event) -> None:
        if event.client is not None and 0 <= self.selected < len(self.plan):
            self.plan[self.selected].position = np.array(self.position.value, float)
            self._plan_changed()

    def _kind_edited(self, event) -> None:
        if event.client is not None and 0 <= self.selected < len(self.plan):
            self.plan[self.selected].kind = self.kind.value
            self._plan_changed()

    def _moved_by_handle(self, index: int, position: np.ndarray) -> None:
        if 0 <= index < len(self.plan):
            self.plan[index].position = position
            self._plan_changed(redraw_handle=False)

    def _label(self, k: int, w: PlanWaypoint) -> str:
        x, y, z = w.position
        return f"{k + 1}: {w.kind} ({x:.2f}, {y:.2f}, {z:.2f})"

    def _plan_changed(self, redraw_handle: bool = True) -> None:
        """GUI list, number inputs and 3D view follow the plan."""
        labels = [self._label(k, w) for k, w in enumerate(self.plan)] or ["none"]
        self.select.options = labels
        chosen = labels[self.selected] if 0 <= self.selected < len(self.plan) else "none"
        if self.select.value != chosen:
            self.select.value = chosen
        if 0 <= self.selected < len(self.plan):
            w = self.plan[self.selected]
            self.position.value = tuple(float(c) for c in w.position)
            self.kind.value = w.kind
        rows = ["| # | kind | x | y | z |", "|---|---|---|---|---|"]
        rows += [f"| {k + 1} | {w.kind} | {w.position[0]:.2f} | {w.position[1]:.2f} | {w.position[2]:.2f} |"
                 for k, w in enumerate(self.plan)]
        self.plan_md.content = "\n".join(rows) if self.plan else "empty plan"
        points = [w.position for w in self.plan]
        if redraw_handle:
            self.view.draw(points, self.selected)
        else:
            selected = self.view.selected
            self.view.draw(points, -1)  # keep the handle where the user holds it
            self.view.selected = selected

    # ----- the vehicle's mission -----
    def _upload(self) -> None:
        v = self.app.selected_vehicle()
        if v is None:
            self.status.content = "select a vehicle first"
            return
        items = plan_to_items(self.plan)
        sid = v.state.system_id
        start = self.app.clock()
        self.status.content = f"uploading {len(items)} items"

        def done(ok: bool, text: str) -> None:
            self.status.content = (f"**uploaded** {len(items)} items in {1000 * (self.app.clock() - start):.0f} ms"
                                   if ok else f"**upload failed**: {text}")
            if ok:
                self._remember(sid, items)  # our own items: LOCAL_NED, always decodable
        with self.app.lock:
            v.missions.upload(items, start, done)

    def _download(self) -> None:
        v = self.app.selected_vehicle()
        if v is None:
            self.status.content = "select a vehicle first"
            return
        sid = v.state.system_id

        def done(ok: bool, text: str, items) -> None:
            if not ok:
                self.status.content = f"**download failed**: {text}"
                return
            home_z = float(v.state.home[2]) if v.state.home is not None else 0.0
            try:
                plan = items_to_plan(items, v.state.origin, home_z)
                self._remember(sid, items)
            except ValueError as e:  # e.g. a global frame before the vehicle's GPS_GLOBAL_ORIGIN arrived
                self.status.content = f"**downloaded** {len(items)} items, cannot show them: {e}"
                return
            self._set_plan(plan)
            self.status.content = f"**downloaded** {len(items)} items into the plan"
        with self.app.lock:
            v.missions.download(self.app.clock(), done)

    def _clear(self) -> None:
        v = self.app.selected_vehicle()
        if v is None:
            return
        sid = v.state.system_id

        def done(ok: bool, text: str) -> None:
            self.status.content = "**cleared** the vehicle's mission" if ok else f"**clear failed**: {text}"
            if ok:
                self._remember(sid, [])
        with self.app.lock:
            v.missions.clear(self.app.clock(), done)

    def _remember(self, system_id: int, items) -> None:
        v = self.app.link.vehicles.get(system_id)
        home_z = float(v.state.home[2]) if v is not None and v.state.home is not None else 0.0
        origin = v.state.origin if v is not None else None
        positional = [it for it in items if it.command in POSITION_ITEMS]
        points = [w.position for w in items_to_plan(positional, origin, home_z)]
        self.vehicle_missions[system_id] = (points, [it.seq for it in positional])

    def refresh(self) -> None:
        """Progress of the selected vehicle's transfer; each vehicle's mission with its active item."""
        v = self.app.selected_vehicle()
        self.progress.value = 100.0 * v.missions.progress if v is not None else 0.0
        for sid, (points, seqs) in self.vehicle_missions.items():
            model = self.app.mission_views.get(sid)
            vehicle = self.app.link.vehicles.get(sid)
            if model is None or vehicle is None:
                continue
            current = vehicle.state.mission_current
            active = next((k for k, seq in enumerate(seqs) if seq >= current), -1) if current >= 0 else -1
            model.show_mission(points, active)
