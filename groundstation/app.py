"""The browser ground station (viser): live 3D view, vehicle status, commands and parameter tuning, every
control going through MAVLink (groundstation.link), so it works the same with any MAVLink vehicle.

Parameter metadata (unit, range, default, description) comes as data: the registry's JSON export
(`quadstack params`), passed in by the command line. The ground station never imports the flight stack.
"""

import math
import threading
import time
from collections import defaultdict

import numpy as np
import viser
from pymavlink.dialects.v20 import common as M
from viser import uplot

from groundstation.link import GroundLink
from groundstation.scene import VehicleModel, add_room, vehicle_color

FRAME_HZ = 30.0  # scene updates
PANEL_HZ = 4.0  # status text and plot updates
PLOT_SPAN_S = 30.0  # seconds of history in the tuning plot
PX4_SET_MODE = {"HOLD": (4, 3), "MISSION": (4, 4), "RTL": (4, 5), "LAND": (4, 6), "TAKEOFF": (4, 2)}


class GroundStationApp:
    def __init__(self, link: GroundLink, metadata: list[dict], host: str = "127.0.0.1", port: int = 8080):
        self.link = link
        self.metadata = {m["name"]: m for m in metadata}
        self.server = viser.ViserServer(host=host, port=port, label="quadstack ground station")
        self.server.scene.set_up_direction("+z")
        self.server.initial_camera.position = (6.5, -7.5, 5.5)  # outside the room, looking at its centre
        self.server.initial_camera.look_at = (0.0, 0.0, 1.2)
        add_room(self.server.scene)
        self.models: dict[int, VehicleModel] = {}
        self.selected: int | None = None
        self._lock = threading.Lock()
        self._running = False
        self._param_inputs: dict[str, viser.GuiInputHandle] = {}
        self._param_status: dict[str, str] = {}
        self._build_gui()

    # ----- GUI -----
    def _build_gui(self) -> None:
        gui = self.server.gui
        tabs = gui.add_tab_group()
        with tabs.add_tab("Vehicles"):
            self.vehicle_select = gui.add_dropdown("Vehicle", options=["none"], initial_value="none")
            self.vehicle_select.on_update(lambda _: self._select(self.vehicle_select.value))
            self.status_md = gui.add_markdown("waiting for vehicles")
            self.camera_mode = gui.add_dropdown("Camera", options=["free", "top", "follow"], initial_value="free")
            self.camera_mode.on_update(lambda _: self._camera_preset())
            self.log_md = gui.add_markdown("")
        with tabs.add_tab("Commands"):
            self.takeoff_alt = gui.add_number("Take-off height (m)", initial_value=1.5, min=0.2, max=3.5, step=0.1)
            for label, action in (("Arm", self._arm), ("Disarm", self._disarm), ("Take off", self._takeoff),
                                  ("Land", lambda: self._mode("LAND")), ("Return", lambda: self._mode("RTL")),
                                  ("Hold", lambda: self._mode("HOLD")), ("Start mission", lambda: self._mode("MISSION"))):
                button = gui.add_button(label)
                button.on_click(lambda _, a=action: a())
            self.command_md = gui.add_markdown("")
        with tabs.add_tab("Tuning"):
            self.tune_axis = gui.add_dropdown("Axis", options=["x", "y", "z"], initial_value="z")
            empty = np.zeros(2)
            self.tune_plot = gui.add_uplot(
                data=(empty, empty, empty),
                series=(uplot.Series(label="time (s)"),
                        uplot.Series(label="estimate (m)", stroke="#1f77b4", width=1.5),
                        uplot.Series(label="setpoint (m)", stroke="#ff7f0e", width=1.5, dash=(6.0, 4.0))),
                scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
                title="setpoint against estimate", aspect=1.4)
        with tabs.add_tab("Parameters"):
            self.param_download = gui.add_button("Download all")
            self.param_download.on_click(lambda _: self._download_params())
            self.param_progress = gui.add_progress_bar(0.0)
            self.param_search = gui.add_text("Search", initial_value="")
            self.param_search.on_update(lambda _: self._filter_params())
            self.param_md = gui.add_markdown("")
            groups = defaultdict(list)
            for name in self.metadata:
                groups[name.split("_")[0]].append(name)
            for group, names in groups.items():
                with gui.add_folder(group, expand_by_default=False):
                    for name in names:
                        m = self.metadata[name]
                        hint = f"{m['description']} [{m['unit'] or '-'}], range {m['min']:g}..{m['max']:g}, default {m['default']:g}"
                        handle = gui.add_number(name, initial_value=float(m["default"]), min=float(m["min"]),
                                                max=float(m["max"]), step=1 if m["type"] == "int" else None,
                                                hint=hint, disabled=True)
                        handle.on_update(lambda event, n=name: self._param_edited(n, event))
                        self._param_inputs[name] = handle

    def _vehicle(self):
        return self.link.vehicles.get(self.selected) if self.selected is not None else None

    def _select(self, value: str) -> None:
        self.selected = int(value.split()[1]) if value.startswith("vehicle") else None
        self._refresh_param_inputs()

    def _camera_preset(self) -> None:
        mode = self.camera_mode.value
        v = self._vehicle()
        for client in self.server.get_clients().values():
            if mode == "top":
                client.camera.position = (0.0, -0.01, 9.0)
                client.camera.look_at = (0.0, 0.0, 0.0)
            elif mode == "follow" and v is not None and np.all(np.isfinite(v.state.position)):
                p = v.state.position
                client.camera.position = (p[0] - 2.5, p[1] - 2.5, p[2] + 1.5)
                client.camera.look_at = tuple(p)

    # ----- commands (each through MAVLink, each ACK shown) -----
    def _command(self, label: str, command: int, params) -> None:
        v = self._vehicle()
        if v is None:
            self.command_md.content = "select a vehicle first"
            return
        self.command_md.content = f"**{label}**: sent"

        def done(result, text):
            self.command_md.content = f"**{label}**: {text}" + (
                f" ({v.state.statustext[-1].text})" if result not in (None, M.MAV_RESULT_ACCEPTED) and v.state.statustext else "")
        with self._lock:
            v.commands.command(command, params, time.monotonic(), done)

    def _arm(self):
        self._command("arm", M.MAV_CMD_COMPONENT_ARM_DISARM, [1])

    def _disarm(self):
        self._command("disarm", M.MAV_CMD_COMPONENT_ARM_DISARM, [0])

    def _takeoff(self):
        self._command(f"take off to {self.takeoff_alt.value:.1f} m", M.MAV_CMD_NAV_TAKEOFF,
                      [math.nan] * 6 + [float(self.takeoff_alt.value)])

    def _mode(self, name: str):
        main, sub = PX4_SET_MODE[name]
        self._command(name.lower(), M.MAV_CMD_DO_SET_MODE, [M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub])

    # ----- parameters -----
    def _download_params(self) -> None:
        v = self._vehicle()
        if v is not None:
            with self._lock:
                v.params.download(time.monotonic())

    def _refresh_param_inputs(self) -> None:
        v = self._vehicle()
        for name, handle in self._param_inputs.items():  # assign only what changed: each is a websocket message
            value = v.params.values.get(name) if v is not None else None
            if handle.disabled != (value is None):
                handle.disabled = value is None
            if value is not None and name not in v.params.pending:
                m = self.metadata[name]
                if handle.value != value.value:
                    handle.value = value.value
                changed = not math.isclose(value.value, float(m["default"]), rel_tol=1e-6, abs_tol=1e-12)
                label = f"{name} *" if changed else name  # * marks a value changed from its default
                if handle.label != label:
                    handle.label = label

    def _filter_params(self) -> None:
        text = self.param_search.value.strip().upper()
        for name, handle in self._param_inputs.items():
            handle.visible = not text or text in name or text in self.metadata[name]["description"].upper()

    def _param_edited(self, name: str, event) -> None:
        v = self._vehicle()
        if v is None or event.client is None:
            return  # our own refresh, not a person's edit
        value = float(self._param_inputs[name].value)
        known = v.params.values.get(name)
        if known is not None and math.isclose(known.value, value, rel_tol=1e-7, abs_tol=1e-12):
            return
        sent = time.monotonic()
        self.param_md.content = f"{name} = {value:g}: sent"

        def done(confirmed: bool, reason: str) -> None:
            ms = (time.monotonic() - sent) * 1000
            if confirmed:
                self.param_md.content = f"{name} = {value:g}: **confirmed** by the vehicle in {ms:.0f} ms"
            else:
                self.param_md.content = f"{name} = {value:g}: **refused** ({reason})"
            self._refresh_param_inputs()
        with self._lock:
            v.params.set(name, value, sent, done)

    # ----- the loop -----
    def _status_markdown(self) -> str:
        rows = ["| # | armed | mode | landed | battery | link | pos. | est. |", "|---|---|---|---|---|---|---|---|"]
        now = time.monotonic()
        for sid in sorted(self.link.vehicles):
            s = self.link.vehicles[sid].state
            hb = f"{now - s.last_heartbeat_s:.1f} s" if s.last_heartbeat_s else "-"
            battery = f"{s.battery_voltage:.2f} V {s.battery_percent}%" if s.battery_voltage else "-"
            rows.append(f"| {sid} | {'yes' if s.armed else 'no'} | {s.mode} | {s.landed} | {battery} | "
                        f"{100 * s.packet_loss:.1f}% lost, {hb} | {'ok' if s.positioning_ok else 'LOST'} | "
                        f"{'ok' if s.estimator_ok else '-'} |")
        return "\n".join(rows)

    def _log_markdown(self) -> str:
        lines = []
        for sid, v in sorted(self.link.vehicles.items()):
            for line in list(v.state.statustext)[-8:]:
                mark = "**" if line.severity <= M.MAV_SEVERITY_WARNING else ""
                lines.append(f"- #{sid} {mark}{line.text}{mark}")
        return "\n".join(lines[-16:]) or "no messages"

    def _on_status(self, system_id: int, line) -> None:
        if line.severity <= M.MAV_SEVERITY_WARNING:
            for client in self.server.get_clients().values():
                client.add_notification(f"vehicle {system_id}", line.text, color="red", auto_close_seconds=8.0)

    def step(self, now: float) -> None:
        with self._lock:
            self.link.poll(now)
        for sid, v in self.link.vehicles.items():
            if sid not in self.models:
                self.models[sid] = VehicleModel(self.server.scene, sid)
                options = [f"vehicle {k}" for k in sorted(self.link.vehicles)]
                self.vehicle_select.options = options
                if self.selected is None:
                    self.vehicle_select.value = options[0]
                    self._select(options[0])
            s = v.state
            self.models[sid].update(s.position, s.quaternion, f"#{sid} {s.mode}{' armed' if s.armed else ''}")
            self.models[sid].show_setpoint(s.setpoint)
        if self.camera_mode.value == "follow":
            self._camera_preset()

    def run(self) -> None:
        """Scene at FRAME_HZ, panels at PANEL_HZ, until `stop`."""
        self._running = True
        self.link.on_status = self._on_status
        next_panel = 0.0
        period = 1.0 / FRAME_HZ
        while self._running:
            start = time.monotonic()
            self.step(start)
            if start >= next_panel:
                next_panel = start + 1.0 / PANEL_HZ
                self.status_md.content = self._status_markdown()
                self.log_md.content = self._log_markdown()
                v = self._vehicle()
                if v is not None:
                    self.param_progress.value = 100.0 * v.params.progress
                    self._refresh_param_inputs()
                    self._update_plot(v.state)
            time.sleep(max(0.0, period - (time.monotonic() - start)))

    def _update_plot(self, state) -> None:
        """The last PLOT_SPAN_S of the chosen axis: estimate (LOCAL_POSITION_NED) and setpoint
        (POSITION_TARGET_LOCAL_NED), both in K_E."""
        if len(state.history) < 2:
            return
        axis = "xyz".index(self.tune_axis.value)
        # only samples with a setpoint (a flight is commanded): uPlot cannot scale NaN, and a binary array
        # has no null for a gap
        rows = [h for h in state.history if h[0] >= state.history[-1][0] - PLOT_SPAN_S and np.isfinite(h[2][axis])]
        if len(rows) < 2:
            return
        t = np.array([r[0] for r in rows])
        self.tune_plot.data = (t - t[-1], np.array([r[1][axis] for r in rows]), np.array([r[2][axis] for r in rows]))

    def stop(self, *_args) -> None:
        self._running = False

    def close(self) -> None:
        self.server.stop()
        self.link.close()


__all__ = ["GroundStationApp", "vehicle_color"]
