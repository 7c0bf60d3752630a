"""`quadstack replay FILE [FILE2]`: the ground station's 3D view driven by on-board flight logs. Timeline
slider, play and pause, speed 0.1x-10x, step, jump to an event (mode change, parameter change, failsafe,
warning), trails, the tuning plot synchronised to the cursor; a second log is overlaid to compare runs."""

import threading
import time

import numpy as np
import viser

from groundstation.replay_track import ReplayTrack
from groundstation.scene import VehicleModel, add_room
from groundstation.tuning import QUANTITIES
from groundstation.tuning_panel import add_tracking_plot
from logs.reader import FlightLog, LogError

SPEEDS = ("0.1x", "0.25x", "0.5x", "1x", "2x", "5x", "10x")
PLAY_HZ = 30.0
STEP_S = 0.01  # one control step
PLOT_SPAN_S = 20.0
TRUTH_COLOR = (120, 120, 120)


class ReplayApp:
    def __init__(self, paths: list, host: str = "127.0.0.1", port: int = 8080):
        """LogError (logs.reader) if a file cannot be read or has no estimated pose; `damage` lists what damaged
        files let be read (one line each)."""
        logs = [FlightLog(p) for p in paths]
        self.tracks = [ReplayTrack(log, f"#{k + 1} {log.path.name}") for k, log in enumerate(logs)]
        for log, track in zip(logs, self.tracks):
            if not len(track.t):
                raise LogError(f"{log.damage or log.path}; no estimated pose to replay")
        self.damage = [log.damage for log in logs if log.damage]
        self.start_s = min(t.start_s for t in self.tracks)
        self.end_s = max(t.end_s for t in self.tracks)
        self.server = viser.ViserServer(host=host, port=port, label="quadstack replay")
        self.server.scene.set_up_direction("+z")
        self.server.scene.configure_default_lights(cast_shadow=False)
        self.server.initial_camera.position = (6.5, -7.5, 5.5)
        self.server.initial_camera.look_at = (0.0, 0.0, 1.2)
        add_room(self.server.scene)
        self.models = [VehicleModel(self.server.scene, k + 1) for k in range(len(self.tracks))]
        self.ghosts = [self.server.scene.add_icosphere(f"/truth/{k + 1}", radius=0.05, color=TRUTH_COLOR,
                                                       opacity=0.6, visible=False) for k in range(len(self.tracks))]
        self.cursor_s = self.start_s
        self.playing = False
        self._lock = threading.Lock()
        self._running = False
        self._build_gui()
        self.seek(self.start_s)

    @property
    def url(self) -> str:
        """The page's address: the port viser serves on (the next free one when the asked one was taken)."""
        return f"http://{self.server.get_host()}:{self.server.get_port()}"

    def _build_gui(self) -> None:
        gui = self.server.gui
        names = ", ".join(t.label for t in self.tracks)
        gui.add_markdown(f"**Replay** {names}: {self.end_s - self.start_s:.1f} s")
        self.slider = gui.add_slider("Time (s)", min=self.start_s, max=self.end_s, step=STEP_S,
                                     initial_value=self.start_s)
        self.slider.on_update(lambda event: self.seek(self.slider.value) if event.client is not None else None)
        self.play_button = gui.add_button("Play")
        self.play_button.on_click(lambda _: self.toggle_play())
        self.speed = gui.add_dropdown("Speed", options=list(SPEEDS), initial_value="1x")
        buttons = gui.add_button_group("Step", options=("-1 s", "-step", "+step", "+1 s"))
        buttons.on_click(lambda event: self.seek(self.cursor_s + {"-1 s": -1.0, "-step": -STEP_S,
                                                                   "+step": STEP_S, "+1 s": 1.0}[event.target.value]))
        events = [(e.t_s, f"{e.t_s:7.2f} s  #{k + 1} {e.kind}: {e.text}")
                  for k, t in enumerate(self.tracks) for e in t.events]
        events.sort()
        self._events = {label: t for t, label in events}
        self.event_select = gui.add_dropdown("Event", options=list(self._events) or ["none"])
        self.jump_button = gui.add_button("Jump to event")
        self.jump_button.on_click(lambda _: self._jump())
        self.status_md = gui.add_markdown("")
        with gui.add_folder("Tuning plot"):
            self.quantity = gui.add_dropdown("Quantity", options=list(QUANTITIES), initial_value="position")
            self.axis = gui.add_dropdown("Axis", options=list(QUANTITIES["position"].axes), initial_value="z")
            self.quantity.on_update(lambda _: self._quantity_changed())
            self.axis.on_update(lambda _: self.seek(self.cursor_s))
            self.plot = add_tracking_plot(gui, "log #1: setpoint against estimate", "time to cursor (s)")

    def _quantity_changed(self) -> None:
        axes = list(QUANTITIES[self.quantity.value].axes)
        self.axis.options = axes
        if self.axis.value not in axes:
            self.axis.value = axes[-1]
        self.seek(self.cursor_s)

    def _jump(self) -> None:
        if self.event_select.value in self._events:
            self.playing = False
            self.play_button.label = "Play"
            self.seek(self._events[self.event_select.value])

    def toggle_play(self) -> None:
        self.playing = not self.playing
        self.play_button.label = "Pause" if self.playing else "Play"

    def seek(self, t_s: float) -> None:
        """Draw every vehicle, its trail and setpoint, and the plot, at time t_s (s since the run's start)."""
        with self._lock:
            self.cursor_s = float(np.clip(t_s, self.start_s, self.end_s))
            if abs(self.slider.value - self.cursor_s) > STEP_S / 2:
                self.slider.value = self.cursor_s
            lines = []
            for track, model, ghost in zip(self.tracks, self.models, self.ghosts):
                f = track.frame(self.cursor_s)
                model.move(f.position, f.quaternion, f"{track.label} {f.status}")
                model.set_trail(f.trail)
                model.show_setpoint(f.setpoint)
                if f.truth_position is not None:
                    ghost.position = tuple(f.truth_position)
                    ghost.visible = True
                x, y, z = f.position
                lines.append(f"| {track.label} | {f.t_s:.2f} | {f.status} | {x:.3f} | {y:.3f} | {z:.3f} |")
            self.status_md.content = "\n".join(["| log | t (s) | status | x | y | z |", "|---|---|---|---|---|---|"]
                                               + lines)
            q = QUANTITIES[self.quantity.value]
            window = self.tracks[0].tracking(self.quantity.value, q.axes.index(self.axis.value), self.cursor_s,
                                             PLOT_SPAN_S)
            if window is not None:
                self.plot.data = window

    def run(self) -> None:
        """Advance the cursor while playing, at PLAY_HZ, until `stop`."""
        self._running = True
        period = 1.0 / PLAY_HZ
        last = time.monotonic()
        while self._running:
            now = time.monotonic()
            if self.playing:
                speed = float(self.speed.value.rstrip("x"))
                self.seek(self.cursor_s + (now - last) * speed)
                if self.cursor_s >= self.end_s:
                    self.toggle_play()
            last = now
            time.sleep(max(0.0, period - (time.monotonic() - now)))

    def stop(self, *_args) -> None:
        self._running = False

    def close(self) -> None:
        self.server.stop()
