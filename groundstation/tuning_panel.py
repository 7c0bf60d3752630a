"""The Tuning tab: setpoint against estimate (uPlot, live) for position, velocity, attitude and thrust,
and the step-test helper (a position or yaw step in OFFBOARD, then rise time, overshoot, settling time)."""

import math

import numpy as np
import viser
from pymavlink.dialects.v20 import common as M
from viser import uplot

from groundstation.step_test import AXES, SETPOINT_HZ, StepTest, position_target_message
from groundstation.tuning import QUANTITIES, tracking_window

PLOT_SPAN_S = 30.0  # seconds of history in the plot
NO_SETPOINT = ("no setpoint from the vehicle (on the ground, or in a mode without one): the dashed line repeats "
               "the estimate")
OFFBOARD = (6, 0)  # PX4 main mode, sub-mode
HOLD = (4, 3)


def add_tracking_plot(gui: viser.GuiApi, title: str, time_label: str, time_range: tuple[float, float] | None = None):
    """A uPlot of estimate (solid) against setpoint (dashed) over time: the tuning plots' one look. time_range
    (s) fixes the x axis; None scales it to the data."""
    empty = np.zeros(2)
    x_scale = uplot.Scale(time=False, auto=True) if time_range is None else uplot.Scale(time=False, range=time_range)
    return gui.add_uplot(
        data=(empty, empty, empty),
        series=(uplot.Series(label=time_label),
                uplot.Series(label="estimate", stroke="#1f77b4", width=1.5),
                uplot.Series(label="setpoint", stroke="#ff7f0e", width=1.5, dash=(6.0, 4.0))),
        scales={"x": x_scale, "y": uplot.Scale(auto=True)}, title=title, aspect=1.4)


class TuningPanel:
    def __init__(self, gui: viser.GuiApi, app):
        self.app = app
        self.test: StepTest | None = None
        self._next_setpoint_s = 0.0
        self.quantity = gui.add_dropdown("Quantity", options=list(QUANTITIES), initial_value="position")
        self.axis = gui.add_dropdown("Axis", options=list(QUANTITIES["position"].axes), initial_value="z")
        self.quantity.on_update(lambda _: self._quantity_changed())
        # the window's times are relative to its newest sample: a fixed x axis (a chart first filled while its tab
        # was hidden kept the x range of its empty start)
        self.plot = add_tracking_plot(gui, self._title(), "time (s)", (-PLOT_SPAN_S, 0.0))
        self.plot_note = gui.add_markdown("")
        with gui.add_folder("Step test"):
            self.step_axis = gui.add_dropdown("Step axis", options=list(AXES), initial_value="z")
            self.step_size = gui.add_number("Step size (m or deg)", initial_value=0.5, min=-90.0, max=90.0, step=0.05)
            self.step_record = gui.add_number("Record (s)", initial_value=8.0, min=2.0, max=30.0, step=1.0)
            self.step_button = gui.add_button("Run step test")
            self.step_button.on_click(lambda _: self.start_step_test())
            self.step_md = gui.add_markdown("Hovering, the vehicle is held in OFFBOARD where it is, stepped, "
                                            "measured, then put in HOLD.")

    def _title(self) -> str:
        q = QUANTITIES[self.quantity.value]
        return f"{q.label} {self.axis.value} ({q.unit}): setpoint against estimate"

    def _quantity_changed(self) -> None:
        axes = list(QUANTITIES[self.quantity.value].axes)
        self.axis.options = axes
        if self.axis.value not in axes:
            self.axis.value = axes[-1]

    def refresh(self) -> None:
        v = self.app.selected_vehicle()
        title = self._title()
        if self.plot.title != title:
            self.plot.title = title
        if v is None:
            return
        q = QUANTITIES[self.quantity.value]
        window = tracking_window(v.state.series, self.quantity.value, q.axes.index(self.axis.value), PLOT_SPAN_S)
        if window is None:
            return
        t, estimate, setpoint = window
        # Without a setpoint the dashed line is drawn on the estimate and the note says so: a series shown or
        # hidden, a title or a y range changed at run time make uPlot build a new chart, and one built while
        # its tab is hidden keeps a broken x axis; NaN empties the plot.
        self.plot.data = (t, estimate, estimate if setpoint is None else setpoint)
        note = NO_SETPOINT if setpoint is None else ""
        if self.plot_note.content != note:
            self.plot_note.content = note

    # ----- step test -----
    def start_step_test(self) -> None:
        v = self.app.selected_vehicle()
        if v is None:
            self.step_md.content = "select a vehicle first"
            return
        s = v.state
        if not s.armed or s.landed != "in air" or not np.all(np.isfinite(s.position)):
            self.step_md.content = "**step test**: the vehicle must be flying (take off first)"
            return
        size = float(self.step_size.value)
        if self.step_axis.value == "yaw":
            size = math.radians(size)
        hold_at = s.setpoint if s.setpoint is not None else s.position
        try:
            self.test = StepTest(self.step_axis.value, size, hold_at, float(s.attitude[2]), self.app.clock(),
                                 float(self.step_record.value))
        except ValueError as e:
            self.step_md.content = f"**step test**: {e}"
            return
        self.step_md.content = f"**step test** ({self.step_axis.value}, {self.step_size.value:g}): holding"
        self.quantity.value = "attitude" if self.test.axis == "yaw" else "position"
        self._quantity_changed()
        self.axis.value = self.test.axis

    def tick(self, now_s: float) -> None:
        """Called every frame: streams the test's setpoints, switches modes, measures at the end."""
        t, v = self.test, self.app.selected_vehicle()
        if t is None or not t.active:
            return
        if v is None or not v.state.armed:
            t.abort("vehicle lost or disarmed")
            self.step_md.content = f"**step test aborted**: {t.note}"
            return
        if now_s >= self._next_setpoint_s:
            self._next_setpoint_s = now_s + 1.0 / SETPOINT_HZ
            position, yaw = t.setpoint()
            with self.app.lock:
                v.send(position_target_message(v.mav, v.state.system_id, position, yaw))
        if t.wants_mode_request(now_s):
            self._set_mode(v, OFFBOARD, self._offboard_answer)
        phase = t.phase
        t.advance(now_s, v.state.time_boot_ms / 1000.0)
        if phase == "lead" and t.phase == "stepped":
            self.step_md.content = f"**step test** ({t.axis}): stepped, recording {t.record_s:g} s"
        elif t.phase == "done":
            try:
                metrics = t.analyse(v.state.series)
                self.step_md.content = f"**step test** ({t.axis}, {self.step_size.value:g}): {metrics.summary()}"
            except ValueError as e:
                self.step_md.content = f"**step test**: no result ({e})"
            self._set_mode(v, HOLD, None)

    def _offboard_answer(self, result, text: str) -> None:
        if result != M.MAV_RESULT_ACCEPTED and self.test is not None and self.test.active:
            self.test.abort(f"OFFBOARD {text}")
            self.step_md.content = f"**step test aborted**: OFFBOARD {text}"

    def _set_mode(self, v, mode: tuple[int, int], done) -> None:
        with self.app.lock:
            v.commands.command(M.MAV_CMD_DO_SET_MODE, [M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *mode], self.app.clock(),
                               done)
