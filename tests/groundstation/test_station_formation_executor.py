"""The ground station's formation executor without sockets: time, estimates and modes passed in, what it
returns checked against the plan."""

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from formation.instance import Instance
from formation.planner import plan_formation
from groundstation.formation_executor import (
    ARRIVAL_M,
    ARRIVAL_S,
    LEAD_S,
    OFFBOARD_WAIT_S,
    SETPOINT_PERIOD_S,
    SETTLE_MAX_S,
    FormationExecutor,
    ModeRequest,
    Setpoint,
    closest_pair,
    not_ready,
    path_state,
    setpoint_message,
)

#: Two vehicles swapping sides 2 m apart at 1.5 m, then a third waiting: a two-step plan.
PATHS = [np.array([[0.0, -1.0, 0.0, 1.5], [2.0, 1.0, 0.0, 1.5], [3.0, 1.0, 0.0, 1.5]]),
         np.array([[0.0, 1.0, 1.0, 1.5], [2.0, 1.0, 1.0, 1.5], [3.0, 1.0, 2.0, 1.5]])]
IDS = [3, 7]


def test_path_state_interpolates_and_holds_the_ends():
    position, velocity = path_state(PATHS[0], 0.5)
    assert position == pytest.approx([-0.5, 0.0, 1.5]) and velocity == pytest.approx([1.0, 0.0, 0.0])
    assert path_state(PATHS[1], 2.5)[0] == pytest.approx([1.0, 1.5, 1.5])
    assert path_state(PATHS[1], 1.0)[1] == pytest.approx([0.0, 0.0, 0.0])  # waiting in the first step
    for t, end in ((-1.0, 0), (9.0, -1)):
        position, velocity = path_state(PATHS[0], t)
        assert position == pytest.approx(PATHS[0][end, 1:]) and not velocity.any()


def test_closest_pair_ignores_unknown_positions():
    positions = {1: np.array([0.0, 0, 1]), 2: np.array([3.0, 0, 1]), 5: np.array([0.5, 0, 1]),
                 9: np.full(3, np.nan)}
    assert closest_pair(positions) == pytest.approx((0.5, 1, 5))
    assert closest_pair({1: positions[1], 9: positions[9]}) is None


class Fleet:
    """Perfect vehicles: each is where its last setpoint put it, in the mode it was last asked for."""

    def __init__(self, paths=PATHS, ids=IDS):
        self.position = {sid: p[0, 1:].copy() for sid, p in zip(ids, paths)}
        self.mode = dict.fromkeys(ids, "HOLD")
        self.time = dict.fromkeys(ids, 100.0)  # s: the vehicles' clocks need not start at 0
        self.sent: list = []

    def run(self, executor: FormationExecutor, seconds: float, dt: float = 0.01, obey_offboard: bool = True):
        for _ in range(int(round(seconds / dt))):
            for sid in self.time:
                self.time[sid] += dt
            for action in executor.update(self.time, self.position, self.mode):
                self.sent.append((self.time[IDS[0]], action))
                if isinstance(action, Setpoint):
                    self.position[action.system_id] = action.position
                elif action.mode == "HOLD" or obey_offboard:
                    self.mode[action.system_id] = action.mode


def test_flies_the_plan_on_vehicle_time_then_holds():
    fleet, ex = Fleet(), FormationExecutor(PATHS, IDS, ds=0.45)
    fleet.run(ex, LEAD_S - 0.05)
    assert ex.phase == "lead" and set(fleet.mode.values()) == {"HOLD"}
    assert all(np.array_equal(fleet.position[s], p[0, 1:]) for s, p in zip(IDS, PATHS))  # streamed its start
    fleet.run(ex, 0.1)
    assert ex.phase == "running" and set(fleet.mode.values()) == {"OFFBOARD"}
    fleet.run(ex, 1.0)
    assert ex.plan_time == pytest.approx(1.0, abs=0.06)
    # the last setpoint is at most one period old, at 1 m/s
    assert fleet.position[3] == pytest.approx(path_state(PATHS[0], ex.plan_time)[0], abs=SETPOINT_PERIOD_S + 1e-9)
    fleet.run(ex, 2.5)
    assert ex.phase == "done" and set(fleet.mode.values()) == {"HOLD"}
    for sid, path in zip(IDS, PATHS):
        assert fleet.position[sid] == pytest.approx(path[-1, 1:])
    times = [t for t, a in fleet.sent if isinstance(a, Setpoint) and a.system_id == 3]
    gaps = np.diff(times)  # 20 Hz of vehicle time, plus one at the OFFBOARD request, the start and the end
    assert np.max(gaps) < 2 * SETPOINT_PERIOD_S and np.sum(gaps < SETPOINT_PERIOD_S - 1e-9) <= 3
    assert ex.min_distance[0] == pytest.approx(1.0, abs=0.01)  # vehicle 3 passes (1, 0) while 7 waits at (1, 1)
    assert fleet.run(ex, 1.0) is None and not any(isinstance(a, Setpoint) for t, a in fleet.sent if t > 104.6)


def test_plan_clock_is_the_slowest_vehicle():
    fleet, ex = Fleet(), FormationExecutor(PATHS, IDS, ds=0.45)
    fleet.run(ex, LEAD_S + 0.1)
    fleet.time[7] -= 0.5  # vehicle 7's telemetry lags half a second
    fleet.run(ex, 1.0)
    assert ex.plan_time == pytest.approx(0.6, abs=0.06)


def test_proximity_holds_everyone():
    fleet, ex = Fleet(), FormationExecutor(PATHS, IDS, ds=0.45, margin=0.1)
    fleet.run(ex, LEAD_S + 0.5)
    fleet.position[7] = fleet.position[3] + np.array([0.0, 0.34, 0.0])  # below 0.45 - 0.1
    actions = ex.update(fleet.time, fleet.position, fleet.mode)
    assert actions == [ModeRequest(3, "HOLD"), ModeRequest(7, "HOLD")]
    assert ex.phase == "held" and "3 and 7 0.34 m apart" in ex.reason
    assert ex.update(fleet.time, fleet.position, fleet.mode) == []  # nothing more is streamed


def test_refused_or_late_offboard_holds_everyone():
    fleet, ex = Fleet(), FormationExecutor(PATHS, IDS, ds=0.45)
    fleet.run(ex, LEAD_S + 0.1, obey_offboard=False)
    assert ex.mode_refused(7, "denied") == [ModeRequest(3, "HOLD"), ModeRequest(7, "HOLD")]
    assert "vehicle 7 refused OFFBOARD (denied)" in ex.reason and ex.abort() == []
    fleet, ex = Fleet(), FormationExecutor(PATHS, IDS, ds=0.45)
    fleet.run(ex, LEAD_S + OFFBOARD_WAIT_S + 0.1, obey_offboard=False)
    assert ex.phase == "held" and "not in OFFBOARD" in ex.reason


def test_waits_for_every_vehicle_and_aborts():
    ex = FormationExecutor(PATHS, IDS, ds=0.45)
    assert ex.update({3: 1.0}, {}, {}) == [] and "telemetry" in ex.reason
    assert ex.abort() == [ModeRequest(3, "HOLD"), ModeRequest(7, "HOLD")] and ex.phase == "held"
    with pytest.raises(ValueError):
        FormationExecutor(PATHS, [3, 3], ds=0.45)


def test_not_ready_names_the_vehicle():
    at_start = {3: PATHS[0][0, 1:], 7: PATHS[1][0, 1:] + [0.0, 0.2, 0.0]}
    assert not_ready(PATHS, IDS, at_start, {3: True, 7: True}) is None
    assert "vehicle 7 is not flying" in not_ready(PATHS, IDS, at_start, {3: True, 7: False})
    far = {**at_start, 3: at_start[3] + [0.5, 0.0, 0.0]}
    assert "vehicle 3 is 0.50 m from its start" in not_ready(PATHS, IDS, far, {3: True, 7: True})
    assert "vehicle 7: no position" in not_ready(PATHS, IDS, {3: at_start[3]}, {3: True, 7: True})


def test_setpoint_message_is_ned_position_and_velocity():
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = setpoint_message(mav, Setpoint(4, np.array([1.0, 2.0, 1.5]), np.array([0.1, -0.2, 0.3])))
    decoded = mav.decode(bytearray(msg.pack(mav)))
    assert (decoded.target_system, decoded.coordinate_frame) == (4, M.MAV_FRAME_LOCAL_NED)
    assert (decoded.x, decoded.y, decoded.z) == pytest.approx((2.0, 1.0, -1.5))  # north = y, east = x, down
    assert (decoded.vx, decoded.vy, decoded.vz) == pytest.approx((-0.2, 0.1, -0.3))
    assert decoded.type_mask & 0b111111 == 0 and decoded.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE


def test_a_planned_change_is_flown_safely():
    """A real plan: perfect vehicles following the setpoints keep the validator's minimum distance."""
    inst = Instance(starts=[[-1.0, 0.0, 1.5], [0.0, 0.0, 1.5], [1.0, 0.0, 1.5]],
                    targets=[[1.0, 1.0, 2.0], [0.0, 1.0, 2.0], [-1.0, 1.0, 2.0]])
    plan = plan_formation(inst)
    ids = [1, 2, 3]
    fleet, ex = Fleet(plan.paths(), ids), FormationExecutor(plan.paths(), ids, ds=inst.ds)
    fleet.run(ex, LEAD_S + plan.makespan + 1.0)
    assert ex.phase == "done"
    assert ex.min_distance[0] >= plan.validation.min_distance_m - 0.05
    for sid, target in zip(ids, plan.assignment):
        assert fleet.position[sid] == pytest.approx(inst.targets[target])


def test_settles_until_every_vehicle_arrives():
    """The vehicles' prefilter lags the stream: the final points are streamed until every estimate is there."""
    finals = {3: PATHS[0][-1, 1:], 7: PATHS[1][-1, 1:]}
    lagging = {3: finals[3] - [2 * ARRIVAL_M, 0, 0], 7: finals[7]}
    for arrives, reason in ((True, ""), (False, "not every vehicle arrived")):
        fleet, ex = Fleet(), FormationExecutor(PATHS, IDS, ds=0.45)
        fleet.run(ex, LEAD_S + 0.1)
        settling_setpoints, settled_s = [], 0.0
        while ex.active and settled_s < SETTLE_MAX_S + 1.0:
            for sid in IDS:
                fleet.time[sid] += 0.01
            arrived = arrives and settled_s > 1.0
            actions = ex.update(fleet.time, {**lagging, 3: finals[3]} if arrived else lagging, fleet.mode)
            if ex.phase == "settling":
                settled_s += 0.01
                settling_setpoints += [a for a in actions if isinstance(a, Setpoint)]
        assert ex.phase == "done" and ex.reason.startswith(reason)
        assert settled_s == pytest.approx(1.0 + ARRIVAL_S if arrives else SETTLE_MAX_S, abs=0.03)
        assert len(settling_setpoints) > 20
        assert all(np.array_equal(a.position, finals[a.system_id]) and not a.velocity.any() for a in settling_setpoints)
