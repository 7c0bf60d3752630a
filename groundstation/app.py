"""The browser ground station (viser): live 3D view, vehicle status, commands, missions, tuning plots with
the step-test helper, and parameter tuning, every control going through MAVLink (groundstation.link), so it
works the same with any MAVLink vehicle.

Parameter metadata (unit, range, default, description) comes as data: the registry's JSON export
(`quadstack params`), passed in by the command line. The ground station never imports the flight stack.
"""

import math
import threading
import time
from pathlib import Path

import numpy as np
import viser
from pymavlink.dialects.v20 import common as M

from groundstation.fleet_view import FleetView
from groundstation.formation_panel import FormationPanel, set_text
from groundstation.link import GroundLink, Vehicle
from groundstation.logs_panel import LogsPanel
from groundstation.missions_panel import MissionsPanel
from groundstation.parameters_panel import ParametersPanel
from groundstation.positioning_view import PositioningView
from groundstation.scene import MissionView, add_room
from groundstation.signing_panel import SigningPanel
from groundstation.tuning_panel import TuningPanel

#: The loop: the link read and the scene drawn (every vehicle's new pose in one batched update) this often,
#: whenever telemetry comes (50 Hz poses requested); the browser's view is as smooth as this.
FRAME_HZ = 40.0
PANEL_HZ = 4.0  # status text, plots, progress bars
#: Vehicles drawn this many times their true size by default: at 1x a 0.46 m vehicle is a few pixels in the view
#: of the whole room (the Vehicles tab's slider changes it; 1 is true scale).
VEHICLE_SCALE = 2.5
#: (m, deg): a disarmed vehicle's estimate moving less than this from the pose drawn is not redrawn. Its jitter
#: (0.2 mm median, 2 mm at the 90th percentile per pose) wanders past 5 mm now and then, and each scene update
#: makes every browser render the view again: with 25 vehicles on the ground 5 mm still redrew the fleet 20 times
#: a second, which without a GPU kept the page too busy to take a click. At 2.5x scale 2 cm is a pixel or two.
DISARMED_STILL = (0.02, 2.0)
#: s: a heartbeat older than this (1 Hz expected: two missed) shows its age in the status table. At 1.5 s a SITL
#: slowed by a busy machine flipped rows between "ok" and "2 s", and each change rewrites the 25-row table.
HEARTBEAT_LATE_S = 2.5
#: DO_SET_MODE (PX4 main mode, sub-mode) of the modes the Commands tab offers.
PX4_SET_MODE = {"HOLD": (4, 3), "MISSION": (4, 4), "RTL": (4, 5), "LAND": (4, 6), "TAKEOFF": (4, 2),
                "OFFBOARD": (6, 0)}


class GroundStationApp:
    def __init__(self, link: GroundLink, metadata: list[dict], host: str = "127.0.0.1", port: int = 8080,
                 data_dir: Path = Path("var")):
        self.link = link
        self.data_dir = Path(data_dir)  # downloaded vehicle logs go to DATA_DIR/downloads
        self.server = viser.ViserServer(host=host, port=port, label="quadstack ground station")
        self.server.scene.set_up_direction("+z")
        self.server.scene.configure_default_lights(cast_shadow=False)  # shadow maps cost most frames in software
        self.server.initial_camera.position = (6.5, -7.5, 5.5)  # outside the room, looking at its centre
        self.server.initial_camera.look_at = (0.0, 0.0, 1.2)
        add_room(self.server.scene)
        self.positioning = PositioningView(self.server.scene)  # the positioning service: rays and health
        self.link.on_component = self.positioning.handle
        self.fleet = FleetView(self.server.scene)
        self.mission_views: dict[int, MissionView] = {}
        self._pose_seen: dict[int, int] = {}
        self.selected: int | None = None
        self.clock = time.monotonic  # s; tests drive the app on simulated time instead
        self.lock = threading.Lock()  # the link is used by the loop and by the GUI's callback threads
        self._running = False
        self._build_gui({m["name"]: m for m in metadata})
        self.fleet.set_scale(self.vehicle_scale.value)

    @property
    def url(self) -> str:
        """The page's address: the port viser serves on (the next free one when the asked one was taken)."""
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def selected_vehicle(self) -> Vehicle | None:
        return self.link.vehicles.get(self.selected) if self.selected is not None else None

    # ----- GUI -----
    def _build_gui(self, metadata: dict[str, dict]) -> None:
        gui = self.server.gui
        tabs = gui.add_tab_group()
        with tabs.add_tab("Vehicles"):
            self.vehicle_select = gui.add_dropdown("Vehicle", options=["none"], initial_value="none")
            self.vehicle_select.on_update(lambda _: self._select(self.vehicle_select.value))
            self.status_md = gui.add_markdown("waiting for vehicles")
            self.positioning_md = gui.add_markdown("positioning service: not heard")
            self.camera_mode = gui.add_dropdown("Camera", options=["free", "top", "follow"], initial_value="free")
            self.camera_mode.on_update(lambda _: self._camera_preset())
            self.vehicle_scale = gui.add_slider("Vehicle size (x true)", min=1.0, max=5.0, step=0.5,
                                                initial_value=VEHICLE_SCALE)
            self.vehicle_scale.on_update(lambda _: self._scale_vehicles())
            self.log_md = gui.add_markdown("")
            self.signing = SigningPanel(gui, self)
        with tabs.add_tab("Commands"):
            self.takeoff_alt = gui.add_number("Take-off height (m)", initial_value=1.5, min=0.2, max=3.5, step=0.1)
            for label, action in (("Arm", self._arm), ("Disarm", self._disarm), ("Take off", self._takeoff),
                                  ("Land", lambda: self._mode("LAND")), ("Return", lambda: self._mode("RTL")),
                                  ("Hold", lambda: self._mode("HOLD")), ("Start mission", lambda: self._mode("MISSION"))):
                button = gui.add_button(label)
                button.on_click(lambda _, a=action: a())
            self.mode_select = gui.add_dropdown("Mode", options=list(PX4_SET_MODE), initial_value="HOLD")
            self.mode_button = gui.add_button("Set mode")
            self.mode_button.on_click(lambda _: self._mode(self.mode_select.value))
            self.command_md = gui.add_markdown("")
        with tabs.add_tab("Missions"):
            self.missions = MissionsPanel(gui, self.server.scene, self)
        with tabs.add_tab("Tuning"):
            self.tuning = TuningPanel(gui, self)
        with tabs.add_tab("Formation"):
            self.formation = FormationPanel(gui, self.server.scene, self)
        with tabs.add_tab("Parameters"):
            self.parameters = ParametersPanel(gui, self, metadata)
        with tabs.add_tab("Logs"):
            self.logs = LogsPanel(gui, self, self.data_dir / "downloads", self.link.recorder)

    def _select(self, value: str) -> None:
        self.selected = int(value.split()[1]) if value.startswith("vehicle") else None
        with self.lock:
            self.link.focus(self.selected, self.clock())
        self.parameters.refresh()

    def _scale_vehicles(self) -> None:
        self.fleet.set_scale(self.vehicle_scale.value)

    def _camera_preset(self) -> None:
        mode = self.camera_mode.value
        v = self.selected_vehicle()
        for client in self.server.get_clients().values():
            try:
                if mode == "top":
                    client.camera.position = (0.0, -0.01, 9.0)
                    client.camera.look_at = (0.0, 0.0, 0.0)
                elif mode == "follow" and v is not None and np.all(np.isfinite(v.state.position)):
                    p = v.state.position
                    client.camera.position = (p[0] - 2.5, p[1] - 2.5, p[2] + 1.5)
                    client.camera.look_at = tuple(p)
            except RuntimeError:
                # viser sets its per-client asyncio.Event from this thread as well as from its loop; while a page
                # disconnects, the loop's removal of that client's waiter can race the set ("deque mutated during
                # iteration"). That client is gone: its camera does not matter, the ground station must go on.
                continue

    # ----- commands (each through MAVLink, each ACK shown) -----
    def _command(self, label: str, command: int, params) -> None:
        v = self.selected_vehicle()
        if v is None:
            self.command_md.content = "select a vehicle first"
            return
        self.command_md.content = f"**{label}**: sent"

        def done(result, text):
            self.command_md.content = f"**{label}**: {text}" + (
                f" ({v.state.statustext[-1].text})" if result not in (None, M.MAV_RESULT_ACCEPTED) and v.state.statustext else "")
        with self.lock:
            v.commands.command(command, params, self.clock(), done)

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

    # ----- the loop -----
    def _status_markdown(self) -> str:
        rows = ["| # | armed | mode | landed | battery | lost | pos. | est. | mission |",
                "|---|---|---|---|---|---|---|---|---|"]
        now = self.clock()
        for sid in sorted(self.link.vehicles):
            s = self.link.vehicles[sid].state
            # coarse enough to change only when something happens: the table is rewritten only when its text
            # changes, and each rewrite reflows the panel under the operator's pointer
            age = now - s.last_heartbeat_s if s.last_heartbeat_s else None
            # the link: packets lost, and the heartbeat's age once late (short, so that a row of 25 stays one line)
            hb = ", no heartbeat" if age is None else "" if age < HEARTBEAT_LATE_S else f", heartbeat {age:.0f} s"
            battery = f"{s.battery_voltage:.1f} V {s.battery_percent}%" if s.battery_voltage else "-"
            rows.append(f"| {sid} | {'yes' if s.armed else 'no'} | {s.mode} | {s.landed} | {battery} | "
                        f"{100 * s.packet_loss:.0f}%{hb} | {'ok' if s.positioning_ok else 'LOST'} | "
                        f"{'ok' if s.estimator_ok else '-'} | "
                        f"{f'{s.mission_current + 1}/{s.mission_total}' if s.mission_total else '-'} |")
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
        """Read the link; draw the frame: every vehicle whose telemetry brought a new pose since the last one,
        all in one batched update (the server's atomic block: one wake-up of its sender, one websocket frame)."""
        with self.lock:
            self.link.poll(now)
        for sid, v in list(self.link.vehicles.items()):
            if sid not in self.mission_views:
                self._add_vehicle(sid)
            s = v.state
            label = f"#{sid} {s.mode}{' armed' if s.armed else ''}"
            if self._pose_seen.get(sid) != s.pose_updates and (
                    s.armed or label != self.fleet.labels[sid]
                    or self.fleet.moved(sid, s.position, s.quaternion, *DISARMED_STILL)):
                self._pose_seen[sid] = s.pose_updates
                self.fleet.set_pose(sid, s.position, s.quaternion)
                self.fleet.set_label(sid, label)
                self.fleet.show_setpoint(sid, s.setpoint)
        with self.server.atomic():
            self.fleet.draw(now)
            self.positioning.draw({sid: (v.state.position, v.state.quaternion) for sid, v in self.link.vehicles.items()},
                                  now)
            self.tuning.tick(now)
            self.formation.tick(now)
            if self.camera_mode.value == "follow":
                self._camera_preset()

    def _add_vehicle(self, system_id: int) -> None:
        self.fleet.add(system_id)
        self.mission_views[system_id] = MissionView(self.server.scene, system_id)
        options = [f"vehicle {k}" for k in sorted(self.link.vehicles)]
        self.vehicle_select.options = options
        if self.selected is None:
            self.vehicle_select.value = options[0]
            self._select(options[0])

    def refresh_panels(self) -> None:
        with self.server.atomic():
            self._refresh_panels()

    def _refresh_panels(self) -> None:
        set_text(self.status_md, self._status_markdown())
        set_text(self.positioning_md, self.positioning.health.markdown(self.clock()))
        set_text(self.log_md, self._log_markdown())
        self.parameters.refresh()
        self.tuning.refresh()
        self.missions.refresh()
        self.logs.refresh()
        self.signing.refresh()
        self.formation.refresh()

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
                self.refresh_panels()
            time.sleep(max(0.0, period - (time.monotonic() - start)))

    def stop(self, *_args) -> None:
        self._running = False

    def close(self) -> None:
        self.server.stop()
        self.link.close()
