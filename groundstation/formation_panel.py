"""The Formation tab: plan a formation change for the connected vehicles (thesis planner or CAPT, ds, seed or
instance file, from the instance's starts or from where the vehicles are), preview it in the 3D view on a time
slider with Fig. 4.18 (one vehicle's distance to every other against ds; the least distance the vehicles' estimates
kept beside the plan's while it flies), then execute and abort.

Execute flies as `quadstack formation run` does: formation.executor decides (take off to the starts if on the floor,
fly, hold at the targets or fly back and land), groundstation.formation_link sends it over the ground station's
own link; this panel shows. Plan vehicle i is the i-th connected system id."""

import gc
import math
import threading

import numpy as np
import viser
from pymavlink.dialects.v20 import common as M
from viser import uplot

from formation.executor import Finish, FormationExecutor, Phase
from formation.plan import Plan, PlanRefused
from groundstation.formation_layers import FormationLayers
from groundstation.formation_link import LinkedFormation
from groundstation.formation_preview import (
    PLANNERS,
    PlanRequest,
    distance_figure,
    flown_on,
    make_plan,
    request_instance,
    virtual_targets,
)
from groundstation.scene import vehicle_color

STARTS = {"the instance's": False, "where the vehicles are": True}
FINISHES = {"hold at the targets": Finish.HOLD, "fly back and land": Finish.LAND}
PROXIMITY_MARGIN_M = 0.1  # HOLD all when two estimates come closer than ds minus this
LAYER_HZ = 10.0  # preview and closest-pair updates a second
FIGURE_HZ = 0.5  # Fig. 4.18's flown series redrawn this often while a plan flies
PLAY_RATE = 1.0  # plan seconds per wall second when playing
PHASE_TEXT = {Phase.CONNECT: "waiting for every vehicle's telemetry", Phase.CONFIGURE: "configuring",
              Phase.TAKEOFF: "taking off to the starts", Phase.OFFBOARD: "switching to OFFBOARD",
              Phase.PLAN: "flying", Phase.HOLD: "holding at the targets", Phase.LAND: "landing",
              Phase.RESTORE: "restoring REF_TF_POS"}


def plan_markdown(plan: Plan) -> str:
    """Table 4.4's rows of a plan and its totals."""
    rows = ["| phase | step | routes | duration | t_A | t_MC |", "|---|---|---|---|---|---|"]
    for s in plan.steps:
        rows.append(f"| {s.phase} | {s.index} | {s.clique_size} | {s.duration:.2f} s | {1e3 * s.adjacency_s:.1f} ms "
                    f"| {1e3 * s.clique_s:.1f} ms |")
    report = plan.validation
    safe = "safe" if report.ok else f"**NOT SAFE**: {report.reason}"
    rows.append(f"\n{plan.planner}: {len(plan.steps)} steps, makespan {plan.makespan:.2f} s, path "
                f"{plan.path_length:.1f} m, min distance {report.min_distance_m:.3f} m (vehicles {report.pair}, "
                f"ds {plan.instance.ds:g} m), planned in {1e3 * plan.planning_s:.0f} ms; {safe}")
    return "\n".join(rows)


def set_text(handle, text: str) -> None:
    """Write a markdown's content only when it changed: each write re-renders it in every browser."""
    if handle.content != text:
        handle.content = text


class FormationPanel:
    def __init__(self, gui: viser.GuiApi, scene: viser.SceneApi, app):
        self.gui, self.app = gui, app
        self.layers = FormationLayers(scene)
        self.plan: Plan | None = None
        self.paths: list[np.ndarray] = []
        self.system_ids: list[int] = []
        self.executor: FormationExecutor | None = None
        self.flight: LinkedFormation | None = None
        self._planning = threading.Lock()
        self._next_layers_s = 0.0
        self._next_figure_s = 0.0
        self._figure_flown = 0  # flown rows drawn in Fig. 4.18
        self._planned_figure: tuple = (None, None, None)  # (plan, vehicle, distance_figure's data) last drawn
        self._last_tick_s: float | None = None
        self._to_take_off: set[int] = set()  # system ids to arm and take off once their pre-arm checks pass
        self._takeoff_height = 1.5  # m
        self.planner = gui.add_dropdown("Planner", options=list(PLANNERS), initial_value="thesis")
        self.ds = gui.add_number("ds (m)", initial_value=0.45, min=0.1, max=2.0, step=0.05)
        self.seed = gui.add_number("Seed", initial_value=0, min=0, max=1_000_000, step=1)
        self.instance_file = gui.add_text("Instance file", initial_value="", hint="JSON (formation/instance.py); "
                                          "empty: the thesis's first example for the connected vehicles")
        self.starts = gui.add_dropdown("Starts", options=list(STARTS), initial_value="the instance's")
        self.plan_button = gui.add_button("Plan")
        self.plan_button.on_click(lambda _: self.make_plan())
        self.plan_md = gui.add_markdown("no plan")
        with gui.add_folder("Preview"):
            self.time = gui.add_slider("Plan time (s)", min=0.0, max=1.0, step=0.01, initial_value=0.0)
            self.play = gui.add_checkbox("Play", initial_value=False)
            self.show_vehicles = gui.add_checkbox("Plan's vehicles in the view", initial_value=True)
            self.figure_vehicle = gui.add_dropdown("Fig. 4.18 vehicle", options=["-"], initial_value="-")
            self.figure_vehicle.on_update(lambda _: self._draw_figure())
            self.figure_folder = gui.add_folder("Fig. 4.18: distance to every other vehicle", expand_by_default=True)
        self.figure = None
        with gui.add_folder("Flight"):
            self.finish = gui.add_dropdown("At the targets", options=list(FINISHES), initial_value="hold at the targets")
            self.takeoff_button = gui.add_button("Arm and take off all")
            self.takeoff_button.on_click(lambda _: self.take_off_all())
            self.execute_button = gui.add_button("Execute", color="green")
            self.execute_button.on_click(lambda _: self.execute())
            self.abort_button = gui.add_button("Abort (all HOLD)", color="red")
            self.abort_button.on_click(lambda _: self.abort())
            self.flight_md = gui.add_markdown("not flying a plan")

    # ----- planning -----
    def request(self) -> PlanRequest:
        return PlanRequest(vehicles=len(self.app.link.vehicles), planner=self.planner.value, ds=float(self.ds.value),
                           seed=int(self.seed.value), instance_file=self.instance_file.value,
                           vehicle_starts=STARTS[self.starts.value], takeoff_height=float(self.app.takeoff_alt.value))

    def make_plan(self) -> Plan | None:
        """Plan from the fields; the plan replaces the previous one (not while one is flown)."""
        if self.executor is not None and self.executor.active:
            set_text(self.plan_md, "a plan is being flown: abort it first")
            return None
        if not self._planning.acquire(blocking=False):
            return None
        try:
            set_text(self.plan_md, "planning...")
            ids = sorted(self.app.link.vehicles)
            positions = np.array([self.app.link.vehicles[s].state.position for s in ids]).reshape(-1, 3)
            request = self.request()
            instance = request_instance(request, positions)
            plan = make_plan(instance, request.planner)
        except PlanRefused as e:
            set_text(self.plan_md, f"**refused**: {e.reason}")
            return None
        except (ValueError, OSError, KeyError) as e:
            set_text(self.plan_md, f"**cannot plan**: {e}")
            return None
        finally:
            self._planning.release()
        n = len(instance.starts)
        self.system_ids = ids if len(ids) == n else list(range(1, n + 1))
        self.paths = plan.paths()
        self.plan = plan
        self.layers.draw_plan(plan, virtual_targets(instance) if plan.planner == "thesis" else np.empty((0, 3)))
        self.time.max = max(math.ceil(plan.makespan * 100) / 100, 0.05)  # s, on the slider's 0.01 s steps
        self.time.value = 0.0
        set_text(self.plan_md, plan_markdown(plan))
        options = [str(s) for s in self.system_ids]
        self.figure_vehicle.options = options
        self.figure_vehicle.value = options[_featured(plan)]
        self._draw_figure()
        return plan

    def _draw_figure(self) -> None:
        """Fig. 4.18 for the chosen vehicle: a new uPlot per plan or vehicle (the series follow N)."""
        if self.plan is None or self.figure_vehicle.value not in [str(s) for s in self.system_ids]:
            return
        vehicle = self.system_ids.index(int(self.figure_vehicle.value))
        others = [s for s in self.system_ids if s != self.system_ids[vehicle]]
        series = [uplot.Series(label="t (s)"),
                  uplot.Series(label=f"ds {self.plan.instance.ds:g} m", stroke="#d62728", width=2.0, dash=(6.0, 4.0)),
                  uplot.Series(label="least of all pairs", stroke="#000000", width=2.0),
                  uplot.Series(label="least flown (estimates)", stroke="#ff7f0e", width=2.0)]
        series += [uplot.Series(label=f"to {s}", stroke="#%02x%02x%02x" % vehicle_color(s), width=1.0) for s in others]
        if self.figure is not None:
            self.figure.remove()
        with self.figure_folder:
            self.figure = self.gui.add_uplot(
                data=self._figure_data(vehicle), series=tuple(series),
                title=f"vehicle {self.system_ids[vehicle]} (m) over plan time (s)",
                scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
                legend=uplot.Legend(show=False), aspect=1.3)

    def _figure_data(self, vehicle: int) -> tuple:
        """(t, ds, the plan's least pairwise distance, the flown one, the vehicle's to every other)."""
        plan, drawn, data = self._planned_figure
        if plan is not self.plan or drawn != vehicle:
            data = distance_figure(self.paths, vehicle)
            self._planned_figure = (self.plan, vehicle, data)
        t, to_others, least = data
        flown = self.executor.result.flown if self.executor is not None else []
        self._figure_flown = len(flown)
        return (t, np.full(len(t), self.plan.instance.ds), least, flown_on(t, flown), *to_others)

    def _update_flown(self) -> None:
        """Redraw Fig. 4.18's data when the executor flew more of the plan."""
        if self.figure is None or self.executor is None or len(self.executor.result.flown) == self._figure_flown:
            return
        self.figure.data = self._figure_data(self.system_ids.index(int(self.figure_vehicle.value)))

    # ----- flight -----
    def take_off_all(self) -> None:
        """Arm every connected vehicle as soon as its pre-arm checks pass, and take it off (once armed) to the
        Commands tab's height."""
        self._to_take_off = set(self.app.link.vehicles)
        self._takeoff_height = float(self.app.takeoff_alt.value)
        set_text(self.flight_md, f"taking off {len(self._to_take_off)} vehicles to {self._takeoff_height:g} m "
                                 "as their pre-arm checks pass")

    def _arm_ready(self) -> None:
        for sid in sorted(self._to_take_off):
            v = self.app.link.vehicles.get(sid)
            if v is None or not v.state.prearm_ok:
                continue
            self._to_take_off.discard(sid)

            def armed(result, text, v=v, sid=sid):
                if result == M.MAV_RESULT_ACCEPTED:
                    v.commands.command(M.MAV_CMD_NAV_TAKEOFF, [math.nan] * 6 + [self._takeoff_height],
                                       self.app.clock())
                else:
                    set_text(self.flight_md, f"vehicle {sid}: arm {text}")
            with self.app.lock:
                v.commands.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1], self.app.clock(), armed)

    def execute(self) -> None:
        """Fly the plan with the connected vehicles (taken off to the starts if on the floor), then hold or land."""
        if self.plan is None:
            set_text(self.flight_md, "plan first")
            return
        if self.executor is not None and self.executor.active:
            return
        if self.plan.validation is not None and not self.plan.validation.ok:
            set_text(self.flight_md, f"**refused**: the plan is not safe ({self.plan.validation.reason})")
            return
        missing = [s for s in self.system_ids if s not in self.app.link.vehicles]
        if missing:
            set_text(self.flight_md, f"**cannot start**: vehicles {missing} not connected")
            return
        self.executor = FormationExecutor(self.paths, self.system_ids, self.plan.instance.ds, PROXIMITY_MARGIN_M,
                                          FINISHES[self.finish.value])
        self.flight = LinkedFormation(self.executor, self.app.link.vehicles)
        gc.freeze()  # what lives now stays out of every collection: a full one must not pause the setpoints
        self._to_take_off = set()
        self.play.value = False
        self._draw_figure()

    def abort(self) -> None:
        if self.flight is not None:
            with self.app.lock:
                self.flight.abort("aborted by the operator", self.app.clock())

    # ----- every frame -----
    def tick(self, now_s: float) -> None:
        """Fly the executor, advance a playing preview, redraw the layers (at LAYER_HZ)."""
        dt = 0.0 if self._last_tick_s is None else now_s - self._last_tick_s
        self._last_tick_s = now_s
        if self._to_take_off:
            self._arm_ready()
        vehicles = self.app.link.vehicles
        ex = self.executor
        if ex is not None and (ex.active or ex.pending):
            with self.app.lock:
                self.flight.step(self.app.clock())
        if self.plan is None or now_s < self._next_layers_s:
            return
        self._next_layers_s = now_s + 1.0 / LAYER_HZ
        if now_s >= self._next_figure_s:
            self._next_figure_s = now_s + 1.0 / FIGURE_HZ
            self._update_flown()
        if ex is not None and ex.active:
            t = ex.plan_time()
        elif self.play.value:
            start = 0.0 if self.time.value >= self.plan.makespan - 0.01 else self.time.value  # at the end: again
            t = start + PLAY_RATE * max(dt, 1.0 / LAYER_HZ)
            if t >= self.plan.makespan:
                t, self.play.value = self.plan.makespan, False
        else:
            t = self.time.value
        if abs(t - self.time.value) > 1e-9:
            self.time.value = round(t, 2)
        colors = np.array([vehicle_color(s) for s in self.system_ids]) if self.show_vehicles.value else None
        planned = self.layers.show_time(self.plan, self.paths, t, colors)
        live = np.array([vehicles[s].state.position for s in self.system_ids if s in vehicles]).reshape(-1, 3)
        flying = any(v.state.armed for v in vehicles.values())
        if flying and len(live) >= 2:
            self.layers.show_closest(live, [f"#{s}" for s in self.system_ids if s in vehicles], self.plan.instance.ds)
        else:
            self.layers.show_closest(planned, [f"#{s}" for s in self.system_ids], self.plan.instance.ds)

    def refresh(self) -> None:
        ex = self.executor
        if ex is None:
            return
        r = ex.result
        seen = "" if r.min_estimated_pair is None else (f", closest {r.min_estimated_distance_m:.2f} m "
                                                        f"(#{r.min_estimated_pair[0]}-#{r.min_estimated_pair[1]})")
        arrived = "" if not r.arrival_error_m else f", arrived within {100 * max(r.arrival_error_m):.1f} cm"
        if ex.phase is Phase.ABORTED:
            text = f"**HOLD all**: {r.reason}"
        elif ex.phase is Phase.DONE:
            text = "done: " + ("every vehicle in HOLD at its target" if ex.finish is Finish.HOLD else "landed")
        else:
            text = PHASE_TEXT[ex.phase]
        set_text(self.flight_md, f"{text} (plan time {ex.plan_time():.1f} / {ex.plan.makespan:.1f} s{seen}{arrived})")


def _featured(plan: Plan) -> int:
    """Fig. 4.18's vehicle: one of the first correction step (as the thesis's vehicle 12), else of the last step."""
    for step in plan.steps:
        if step.phase == "correction":
            return step.motions[0].vehicle
    return plan.steps[-1].motions[0].vehicle if plan.steps else 0
