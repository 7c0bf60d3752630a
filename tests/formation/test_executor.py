"""The formation executor on plain values: scripted vehicles report, the executor answers, time advances only
when the test says so.

The vehicles follow their OFFBOARD setpoints through the flight stack's own reference prefilter (REF_TF_POS), as
the reference a vehicle's cascades track would, and take off, hold and land as quadstack's vehicle does."""

import functools

import numpy as np
import pytest

from flightstack.guidance.prefilter import third_order_lag
from formation.executor import (
    HOLD_AT_TARGETS_S,
    MAX_TRIES,
    SETPOINT_PERIOD_S,
    Arm,
    Finish,
    FormationExecutor,
    Land,
    Phase,
    ReadParam,
    SetMode,
    SetParam,
    Setpoint,
    StreamPositions,
    TakeOff,
    VehicleReport,
)
from formation.setpoints import FLIGHT_TF_POS, PlanSetpoints, there_and_back

DS = 0.8
# three vehicles standing 1 m apart below their starts; vehicles 1 and 2 swap sides at 1 m height offset
PATHS = [np.array([[0.0, -1.0, 0.0, 1.0], [4.0, 1.0, 0.0, 1.0]]),
         np.array([[0.0, 1.0, 0.0, 2.0], [4.0, -1.0, 0.0, 2.0]]),
         np.array([[0.0, 0.0, 1.0, 1.0], [4.0, 0.0, 1.0, 1.0]])]
SPAWN = [(-1.0, 0.0), (1.0, 0.0), (0.0, 1.0)]
FLOOR = 0.08  # m: a standing vehicle's height


@functools.lru_cache
def _lag(tf: float, dt: float):
    return third_order_lag(tf, dt)


class Fleet:
    """Kinematic stand-ins for vehicles 1..N on one clock, each booted `boot_s` before the test."""

    def __init__(self, spawn=SPAWN, hovering: dict[int, np.ndarray] | None = None, boot_s: float = 30.0):
        self.now = boot_s
        self.pos = {k + 1: np.array([x, y, FLOOR]) for k, (x, y) in enumerate(spawn)}
        self.armed = dict.fromkeys(self.pos, False)
        self.mode = dict.fromkeys(self.pos, "HOLD")
        for k, p in (hovering or {}).items():
            self.pos[k], self.armed[k] = np.array(p, float), True
        self.tf_pos = dict.fromkeys(self.pos, 0.5)
        self.tf_told: set[int] = set()  # vehicles that reported REF_TF_POS (answering a read or a set)
        self.ready = dict.fromkeys(self.pos, True)
        self.lag = dict.fromkeys(self.pos, 0.0)  # s each vehicle's clock lags
        self.displaced: dict[int, np.ndarray] = {}  # estimate offsets added to what a vehicle reports
        self.obey = True
        self.sent: list = []
        self.target: dict[int, np.ndarray] = {}
        self.reference: dict[int, np.ndarray] = {}  # prefilter state (value, rate, acceleration) x (x, y, z)
        self._climb: dict[int, float] = {}

    def reports(self) -> dict[int, VehicleReport]:
        return {k: VehicleReport(self.now - self.lag[k], self.pos[k] + self.displaced.get(k, 0.0), np.zeros(3),
                                 self.armed[k], self.mode[k], self.armed[k] and self.pos[k][2] > 0.3, self.ready[k],
                                 self.tf_pos[k] if k in self.tf_told else None) for k in self.pos}

    def apply(self, action) -> None:
        self.sent.append((self.now, action))
        if not self.obey:
            return
        k = action.system_id
        if isinstance(action, Setpoint):
            self.target[k] = action.position
        elif isinstance(action, (ReadParam, SetParam)):
            self.tf_pos[k] = action.value if isinstance(action, SetParam) else self.tf_pos[k]
            self.tf_told.add(k)
        elif isinstance(action, Arm):
            self.armed[k] = self.ready[k]
        elif isinstance(action, TakeOff) and self.armed[k]:
            self.mode[k], self._climb[k] = "TAKEOFF", self.pos[k][2] + action.height
        elif isinstance(action, SetMode):
            self.mode[k] = action.mode
            self.reference[k] = np.vstack([self.pos[k], np.zeros((2, 3))])
        elif isinstance(action, Land):
            self.mode[k] = "LAND"

    def advance(self, seconds: float) -> None:
        self.now += seconds
        for k in self.pos:
            if self.mode[k] == "OFFBOARD" and k in self.target and seconds > 0:
                a, b = _lag(self.tf_pos[k], round(seconds, 6))
                self.reference[k] = a @ self.reference[k] + np.outer(b, self.target[k])
                self.pos[k] = self.reference[k][0].copy()
            elif self.mode[k] == "TAKEOFF":
                self.pos[k][2], self.mode[k] = self._climb[k], "HOLD"
            elif self.mode[k] == "LAND":
                self.pos[k][2], self.armed[k], self.mode[k] = FLOOR, False, "HOLD"

    def step(self, executor: FormationExecutor, seconds: float = SETPOINT_PERIOD_S) -> list:
        self.advance(seconds)
        out = executor.update(self.reports())
        for action in out:
            self.apply(action)
        return out

    def run_until(self, executor, condition, limit_s: float = 200.0) -> None:
        end = self.now + limit_s
        while not condition() and self.now < end:
            self.step(executor)
        assert condition(), (executor.phase, executor.result)


def _planned_least(paths) -> float:
    program = PlanSetpoints(paths)
    times = np.linspace(0.0, program.makespan, 2001)
    planned = np.array([program.all_planned(t) for t in times])
    return min(np.linalg.norm(planned[:, a] - planned[:, b], axis=1).min() for a, b in ((0, 1), (0, 2), (1, 2)))


def test_from_the_floor_there_and_back_and_land():
    fleet = Fleet()
    ex = FormationExecutor(PATHS, [1, 2, 3], DS, margin=0.15)
    fleet.run_until(ex, lambda: ex.phase is Phase.PLAN)
    assert all(fleet.armed.values()) and fleet.tf_pos == pytest.approx(dict.fromkeys([1, 2, 3], FLIGHT_TF_POS))
    takeoffs = {a.system_id: a.height for _, a in fleet.sent if isinstance(a, TakeOff)}
    assert takeoffs == pytest.approx({1: 0.92, 2: 1.92, 3: 0.92})  # relative to the floor stance
    assert {a.system_id for _, a in fleet.sent if isinstance(a, StreamPositions)} == {1, 2, 3}
    assert {a.system_id for _, a in fleet.sent if isinstance(a, ReadParam)} == {1, 2, 3}
    fleet.run_until(ex, lambda: ex.finished)
    assert ex.phase is Phase.DONE and not ex.result.aborted
    assert fleet.tf_pos == pytest.approx({1: 0.5, 2: 0.5, 3: 0.5})  # restored
    assert not any(fleet.armed.values())
    for k, (x, y) in enumerate(SPAWN):  # landed where they took off
        assert fleet.pos[k + 1] == pytest.approx([x, y, FLOOR], abs=1e-6)
    out = ex.result.as_json(DS)
    assert out["finished"] and out["all_arrived"] and out["max_arrival_error_m"] < 1e-6
    # the vehicles' references are the plan: their least distance is the plan's there and back
    least = _planned_least(there_and_back(PATHS, HOLD_AT_TARGETS_S))
    assert ex.result.min_estimated_distance_m == pytest.approx(least, abs=0.02)
    flown = np.array(ex.result.flown)
    assert flown[:, 1].min() == pytest.approx(least, abs=0.02)
    assert flown[0, 0] == pytest.approx(0.0, abs=1e-3) and flown[-1, 0] == pytest.approx(2 * 4.0 + HOLD_AT_TARGETS_S)


def test_hovering_vehicles_fly_to_the_targets_and_hold_there():
    """Vehicles already in the air near their starts are not taken off; Finish.HOLD ends in HOLD at the targets."""
    hovering = {k + 1: p[0, 1:] + [0.1, 0.0, 0.0] for k, p in enumerate(PATHS)}
    fleet = Fleet(hovering=hovering)
    ex = FormationExecutor(PATHS, [1, 2, 3], DS, finish=Finish.HOLD)
    fleet.run_until(ex, lambda: ex.finished)
    assert ex.phase is Phase.DONE, ex.result
    assert not any(isinstance(a, (Arm, TakeOff, Land)) for _, a in fleet.sent)
    assert all(fleet.armed.values()) and set(fleet.mode.values()) == {"HOLD"}
    for k, p in enumerate(PATHS):
        assert fleet.pos[k + 1] == pytest.approx(p[-1, 1:], abs=1e-3)
    assert fleet.tf_pos == pytest.approx({1: 0.5, 2: 0.5, 3: 0.5})
    assert ex.result.min_estimated_distance_m == pytest.approx(_planned_least(PATHS), abs=0.02)
    assert ex.plan_time() == pytest.approx(ex.plan.makespan)


def test_setpoints_follow_vehicle_time_not_updates():
    """Twenty updates in one instant send one batch; 1 s of vehicle time sends 50, however it is ticked."""
    fleet = Fleet()
    ex = FormationExecutor(PATHS, [1, 2, 3], DS)
    fleet.run_until(ex, lambda: ex.phase is Phase.PLAN)

    def setpoints() -> int:
        return sum(isinstance(a, Setpoint) and a.system_id == 1 for _, a in fleet.sent)
    before = setpoints()
    for _ in range(20):
        fleet.step(ex, 0.0)
    assert setpoints() - before <= 1
    for dt, n, expected in ((0.04, 25, 25), (0.005, 200, 50)):
        before = setpoints()
        for _ in range(n):
            fleet.step(ex, dt)
        assert setpoints() - before == expected


def test_the_clock_is_the_slowest_vehicle():
    fleet = Fleet()
    ex = FormationExecutor(PATHS, [1, 2, 3], DS)
    fleet.run_until(ex, lambda: ex.flight_time() is not None and ex.flight_time() > 1.0)
    before = ex.flight_time()
    fleet.lag[2] = 0.5  # vehicle 2's telemetry falls half a second behind
    for _ in range(50):
        fleet.step(ex)
    assert ex.flight_time() == pytest.approx(before + 0.5, abs=0.03)


def test_estimates_too_close_put_every_vehicle_in_hold():
    fleet = Fleet()
    ex = FormationExecutor(PATHS, [1, 2, 3], DS, margin=0.15)
    fleet.run_until(ex, lambda: ex.flight_time() is not None and ex.flight_time() > 3.0)
    streamed = sum(isinstance(a, Setpoint) for _, a in fleet.sent)
    # vehicle 3's estimate jumps to 0.6 m from vehicle 1's: below ds - margin = 0.65 m
    fleet.displaced[3] = fleet.pos[1] + np.array([0.6, 0.0, 0.0]) - fleet.pos[3]
    sent = fleet.step(ex)
    assert ex.phase is Phase.ABORTED and ex.result.aborted and "vehicles 1 and 3" in ex.result.reason
    assert sent == [SetMode(1, "HOLD"), SetMode(2, "HOLD"), SetMode(3, "HOLD")]
    for _ in range(100):
        fleet.step(ex)
    assert sum(isinstance(a, Setpoint) for _, a in fleet.sent) == streamed  # nothing streamed since
    assert not ex.pending and ex.finished and set(fleet.mode.values()) == {"HOLD"}


def test_a_hold_without_effect_is_repeated_on_vehicle_time():
    fleet = Fleet()
    ex = FormationExecutor(PATHS, [1, 2, 3], DS)
    fleet.run_until(ex, lambda: ex.phase is Phase.PLAN)
    fleet.obey = False
    ex.abort("test")
    holds = []
    for _ in range(30):  # 0.6 s in 30 updates: one round of HOLDs
        holds += [a for a in fleet.step(ex) if isinstance(a, SetMode)]
    assert len(holds) == 3
    for _ in range(50):  # 1 s more: the second round
        holds += [a for a in fleet.step(ex) if isinstance(a, SetMode)]
    assert len(holds) == 6 and ex.pending and ex.result.reason == "test"


def test_a_request_without_effect_aborts_with_the_refusal():
    fleet = Fleet()
    ex = FormationExecutor(PATHS, [1, 2, 3], DS)
    fleet.run_until(ex, lambda: ex.phase is Phase.TAKEOFF)
    fleet.obey = False
    ex.refused(1, "arming", "denied")
    fleet.run_until(ex, lambda: ex.finished, limit_s=2 * MAX_TRIES)
    assert ex.result.aborted and "take-off: no effect" in ex.result.reason and "arming refused (denied)" in ex.result.reason


def test_a_refused_offboard_holds_everyone():
    fleet = Fleet()
    ex = FormationExecutor(PATHS, [1, 2, 3], DS)
    fleet.run_until(ex, lambda: any(isinstance(a, SetMode) and a.mode == "OFFBOARD" for _, a in fleet.sent))
    fleet.mode[2] = "HOLD"  # vehicles 1 and 3 switched, vehicle 2 refuses
    ex.refused(2, "OFFBOARD", "denied")
    assert ex.result.aborted and "vehicle 2 refused OFFBOARD (denied)" in ex.result.reason
    assert fleet.step(ex) == [SetMode(1, "HOLD"), SetMode(3, "HOLD")]  # vehicle 2 holds already
    assert not any(isinstance(a, Setpoint) for a in fleet.step(ex))


def test_waits_for_the_pre_arm_checks():
    fleet = Fleet()
    fleet.ready[3] = False
    ex = FormationExecutor(PATHS, [1, 2, 3], DS)
    fleet.run_until(ex, lambda: fleet.armed[1] and fleet.armed[2])
    for _ in range(500):  # 10 s: vehicles 1 and 2 hover, 3 waits on the floor
        fleet.step(ex)
    assert ex.phase is Phase.TAKEOFF and not fleet.armed[3] and fleet.pos[1][2] == pytest.approx(1.0)
    fleet.ready[3] = True
    fleet.run_until(ex, lambda: ex.phase is Phase.PLAN)


@pytest.mark.parametrize("spawn, hovering, finish, why", [
    ([(-1.0, 0.0), (1.0, 0.0), (0.0, -1.0)], None, Finish.LAND, "vehicle 3 stands 2.00 m from below its start"),
    (SPAWN, {3: [0.0, 1.0, 1.5]}, Finish.HOLD, "vehicle 3 hovers 0.50 m from its start"),
])
def test_vehicles_that_cannot_fly_the_plan_from_where_they_are_are_not_flown(spawn, hovering, finish, why):
    fleet = Fleet(spawn, hovering)
    ex = FormationExecutor(PATHS, [1, 2, 3], DS, finish=finish)
    fleet.run_until(ex, lambda: ex.finished)
    assert ex.result.aborted and why in ex.result.reason
    assert not any(isinstance(a, (Arm, TakeOff)) for _, a in fleet.sent)


def test_columns_closer_than_ds_are_not_flown():
    paths = [PATHS[0], PATHS[1], np.array([[0.0, -0.5, 0.0, 2.0], [4.0, -0.5, 1.0, 2.0]])]
    fleet = Fleet([(-1.0, 0.0), (1.0, 0.0), (-0.5, 0.0)])
    ex = FormationExecutor(paths, [1, 2, 3], DS)
    fleet.run_until(ex, lambda: ex.finished)
    assert ex.result.aborted and "vehicles 1 and 3 would climb or descend 0.50 m apart" in ex.result.reason


def test_bad_arguments():
    with pytest.raises(ValueError):
        FormationExecutor(PATHS, [1, 2], DS)
    with pytest.raises(ValueError):
        FormationExecutor(PATHS, [1, 2, 3], DS, margin=DS)
    assert FormationExecutor(PATHS, [1, 2, 3], DS).update({}) == []


def test_a_planned_change_is_flown_safely():
    """A real plan: vehicles following the setpoints keep the validator's minimum distance and arrive."""
    from formation.instance import Instance
    from formation.planner import plan_formation

    inst = Instance(starts=[[-1.0, 0.0, 1.5], [0.0, 0.0, 1.5], [1.0, 0.0, 1.5]],
                    targets=[[1.0, 1.0, 2.0], [0.0, 1.0, 2.0], [-1.0, 1.0, 2.0]])
    plan = plan_formation(inst)
    fleet = Fleet(hovering={k + 1: p for k, p in enumerate(inst.starts)})
    ex = FormationExecutor(plan.paths(), [1, 2, 3], inst.ds, finish=Finish.HOLD)
    fleet.run_until(ex, lambda: ex.finished)
    assert ex.phase is Phase.DONE and ex.result.as_json(inst.ds)["all_arrived"]
    assert ex.result.min_estimated_distance_m >= plan.validation.min_distance_m - 0.01
    for k, target in enumerate(plan.assignment):
        assert fleet.pos[k + 1] == pytest.approx(inst.targets[target], abs=1e-3)
