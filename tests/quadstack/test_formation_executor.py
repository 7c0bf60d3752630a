"""The MAVLink formation executor, sans-IO: fed messages and simulated time, checked on what it sends.

The vehicles here are scripted: points that follow their OFFBOARD setpoints through the flight stack's own
reference prefilter (REF_TF_POS), as the reference a vehicle's cascades track would, and answer
arming, take-off, mode, landing and parameter requests as quadstack's vehicle does (HEARTBEAT with PX4's
custom_mode, LOCAL_POSITION_NED, PARAM_VALUE); time advances only when the test says so."""

import functools
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.guidance.prefilter import third_order_lag
from formation.setpoints import HOLD_AT_TARGETS_S, PlanSetpoints, there_and_back
from frames.ned import enu_to_ned, ned_to_enu
from quadstack.formation_executor import (
    PX4_AUTO,
    PX4_LAND,
    PX4_LOITER,
    PX4_OFFBOARD,
    PX4_TAKEOFF,
    SETPOINT_PERIOD_S,
    FormationExecutor,
    Phase,
)

DS = 0.8
# three vehicles standing 1 m apart below their starts; vehicles 1 and 2 swap sides at 1 m height offset
PATHS = [np.array([[0.0, -1.0, 0.0, 1.0], [4.0, 1.0, 0.0, 1.0]]),
         np.array([[0.0, 1.0, 0.0, 2.0], [4.0, -1.0, 0.0, 2.0]]),
         np.array([[0.0, 0.0, 1.0, 1.0], [4.0, 0.0, 1.0, 1.0]])]
SPAWN = [(-1.0, 0.0), (1.0, 0.0), (0.0, 1.0)]


class ScriptedVehicles:
    """Kinematic stand-ins for quadstack sitl's vehicles 1..N on one simulated clock."""

    def __init__(self, spawn):
        self.now_ms = 0
        self.pos = {k + 1: np.array([x, y, 0.08]) for k, (x, y) in enumerate(spawn)}
        self.armed = {k: False for k in self.pos}
        self.mode = {k: (PX4_AUTO, PX4_LOITER) for k in self.pos}
        self.tf_pos = {k: 0.5 for k in self.pos}
        self.target_z = {}
        self.setpoints = {k: 0 for k in self.pos}  # SET_POSITION_TARGET_LOCAL_NED received
        self.commands: list[tuple[int, int, tuple]] = []  # (system id, command, params)
        self.replies: list = []
        self.displaced: dict[int, np.ndarray] = {}  # estimate offsets added to what the vehicle reports
        self.target: dict[int, np.ndarray] = {}  # the last OFFBOARD setpoint
        self.reference: dict[int, np.ndarray] = {}  # prefilter state (value, rate, acceleration) x (x, y, z)

    def handle(self, system_id, msg) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_READ" or kind == "PARAM_SET":
            if kind == "PARAM_SET":
                self.tf_pos[system_id] = msg.param_value
            self.replies.append((system_id, M.MAVLink_param_value_message(b"REF_TF_POS", self.tf_pos[system_id],
                                                                          M.MAV_PARAM_TYPE_REAL32, 1, 0)))
        elif kind == "COMMAND_LONG":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self.commands.append((system_id, msg.command, p))
            if msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed[system_id] = p[0] == 1
            elif msg.command == M.MAV_CMD_NAV_TAKEOFF:
                self.mode[system_id] = (PX4_AUTO, PX4_TAKEOFF)
                self.target_z[system_id] = self.pos[system_id][2] + p[6]
            elif msg.command == M.MAV_CMD_DO_SET_MODE:
                self.mode[system_id] = (int(p[1]), int(p[2]))
                self.reference[system_id] = np.vstack([self.pos[system_id], np.zeros((2, 3))])
            elif msg.command == M.MAV_CMD_NAV_LAND:
                self.mode[system_id] = (PX4_AUTO, PX4_LAND)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints[system_id] += 1
            self.target[system_id] = ned_to_enu([msg.x, msg.y, msg.z])

    def advance(self, seconds: float) -> None:
        """Simulated time passes: take-offs reach their height and hold, landings touch down and disarm."""
        self.now_ms += int(round(seconds * 1000))
        for k in self.pos:
            if self.mode[k][0] == PX4_OFFBOARD and k in self.target and seconds > 0:
                a, b = _lag(self.tf_pos[k], seconds)
                self.reference[k] = a @ self.reference[k] + np.outer(b, self.target[k])
                self.pos[k] = self.reference[k][0].copy()
            elif self.mode[k] == (PX4_AUTO, PX4_TAKEOFF):
                self.pos[k][2] = self.target_z[k]
                self.mode[k] = (PX4_AUTO, PX4_LOITER)
            elif self.mode[k] == (PX4_AUTO, PX4_LAND):
                self.pos[k][2] = 0.08
                self.armed[k] = False
                self.mode[k] = (PX4_AUTO, PX4_LOITER)

    def telemetry(self):
        """(system id, message) of every vehicle's HEARTBEAT and LOCAL_POSITION_NED now, then the replies."""
        for k in self.pos:
            main, sub = self.mode[k]
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed[k] else 0)
            yield k, M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                                 (main << 16) | (sub << 24), 4, 3)
            x, y, z = enu_to_ned(self.pos[k] + self.displaced.get(k, 0.0))
            yield k, M.MAVLink_local_position_ned_message(self.now_ms, x, y, z, 0.0, 0.0, 0.0)
        replies, self.replies = self.replies, []
        yield from replies


@functools.lru_cache
def _lag(tf: float, dt: float):
    return third_order_lag(tf, dt)


def _from(system_id: int, msg):
    """msg as received from system_id, component 1 (packed and parsed, as the socket wrapper hands it over)."""
    packed = msg.pack(M.MAVLink(None, srcSystem=system_id, srcComponent=1))
    return M.MAVLink(None).parse_char(packed)


def _step(executor, vehicles, seconds=SETPOINT_PERIOD_S):
    """seconds of simulated time: the vehicles report, the executor ticks, the vehicles take what it sent."""
    vehicles.advance(seconds)
    for k, msg in list(vehicles.telemetry()):
        executor.receive(_from(k, msg))
    sent = executor.tick()
    for k, msg in sent:
        vehicles.handle(k, msg)
    return sent


def _run_until(executor, vehicles, condition, limit_s=200.0):
    t = 0.0
    while not condition() and t < limit_s:
        _step(executor, vehicles)
        t += SETPOINT_PERIOD_S
    assert condition(), (executor.phase, executor.result)


def test_a_whole_flight_on_scripted_vehicles():
    vehicles = ScriptedVehicles(SPAWN)
    ex = FormationExecutor(PATHS, [1, 2, 3], DS, margin=0.15, tf_pos=0.2)
    _run_until(ex, vehicles, lambda: ex.phase is Phase.PLAN)
    assert all(vehicles.armed.values()) and vehicles.tf_pos == pytest.approx({1: 0.2, 2: 0.2, 3: 0.2})
    takeoffs = {k: p[6] for k, c, p in vehicles.commands if c == M.MAV_CMD_NAV_TAKEOFF}
    assert takeoffs == pytest.approx({1: 0.92, 2: 1.92, 3: 0.92})  # relative to the floor stance at 0.08 m
    _run_until(ex, vehicles, lambda: ex.finished)
    assert ex.phase is Phase.DONE and not ex.result.aborted
    assert vehicles.tf_pos == pytest.approx({1: 0.5, 2: 0.5, 3: 0.5})  # restored
    assert not any(vehicles.armed.values())
    out = ex.result.as_json(DS)
    assert out["landed"] and out["all_arrived"] and out["max_arrival_error_m"] < 1e-6
    # the scripted vehicles' references are the plan: their least distance is the plan's there and back
    program = PlanSetpoints(there_and_back(PATHS, HOLD_AT_TARGETS_S))
    times = np.linspace(0.0, program.makespan, 2001)
    planned = np.array([program.all_planned(t) for t in times])
    least = min(np.linalg.norm(planned[:, a] - planned[:, b], axis=1).min() for a, b in ((0, 1), (0, 2), (1, 2)))
    assert ex.result.min_estimated_distance_m == pytest.approx(least, abs=0.02)
    assert ex.result.min_estimated_distance_m >= DS - 0.15


def test_setpoints_follow_simulated_time_not_ticks():
    """Twenty ticks in one instant send one batch; 1 s of simulated time sends 50, however it is ticked."""
    vehicles = ScriptedVehicles(SPAWN)
    ex = FormationExecutor(PATHS, [1, 2, 3], DS)
    _run_until(ex, vehicles, lambda: ex.phase is Phase.PLAN)
    before = dict(vehicles.setpoints)
    for _ in range(20):
        _step(ex, vehicles, 0.0)
    assert all(vehicles.setpoints[k] - before[k] <= 1 for k in before)
    before = dict(vehicles.setpoints)
    for _ in range(25):
        _step(ex, vehicles, 0.04)  # half the ticks, twice as far apart: one batch each
    assert all(vehicles.setpoints[k] - before[k] == 25 for k in before)
    before = dict(vehicles.setpoints)
    for _ in range(200):
        _step(ex, vehicles, 0.005)
    assert all(vehicles.setpoints[k] - before[k] == 50 for k in before)


def test_estimates_too_close_put_every_vehicle_in_hold():
    vehicles = ScriptedVehicles(SPAWN)
    ex = FormationExecutor(PATHS, [1, 2, 3], DS, margin=0.15)
    _run_until(ex, vehicles, lambda: ex.phase is Phase.PLAN)
    _run_until(ex, vehicles, lambda: ex.flight_time() > 3.0)
    streamed = dict(vehicles.setpoints)
    # vehicle 3's estimate jumps to 0.6 m from vehicle 1's: below ds - margin = 0.65 m
    vehicles.displaced[3] = vehicles.pos[1] + np.array([0.6, 0.0, 0.0]) - vehicles.pos[3]
    sent = _step(ex, vehicles)
    assert ex.phase is Phase.ABORTED and ex.result.aborted
    assert "vehicles 1 and 3" in ex.result.reason
    holds = {k for k, msg in sent if msg.get_type() == "COMMAND_LONG" and msg.command == M.MAV_CMD_DO_SET_MODE
             and (msg.param2, msg.param3) == (PX4_AUTO, PX4_LOITER)}
    assert holds == {1, 2, 3}
    assert not any(msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for _, msg in sent)
    assert all(m == (PX4_AUTO, PX4_LOITER) for m in vehicles.mode.values())
    for _ in range(100):
        _step(ex, vehicles)
    assert vehicles.setpoints == streamed  # nothing streamed since
    assert not ex.pending and ex.finished


def test_a_refused_hold_is_repeated_on_simulated_time():
    """A HOLD that does not take effect is sent again every RETRY_S of simulated time, not every tick."""
    vehicles = ScriptedVehicles(SPAWN)
    ex = FormationExecutor(PATHS, [1, 2, 3], DS)
    _run_until(ex, vehicles, lambda: ex.phase is Phase.PLAN)
    vehicles.handle = lambda system_id, msg: None  # from now on the vehicles ignore everything
    ex.abort("test")
    count = 0
    for _ in range(30):  # 0.6 s of simulated time in 30 ticks: one round of HOLDs
        count += sum(msg.get_type() == "COMMAND_LONG" for _, msg in _step(ex, vehicles))
    assert count == 3
    for _ in range(50):  # 1 s more: the second round
        count += sum(msg.get_type() == "COMMAND_LONG" for _, msg in _step(ex, vehicles))
    assert count == 6
    assert ex.pending


def test_a_vehicle_not_below_its_start_is_not_flown():
    vehicles = ScriptedVehicles([(-1.0, 0.0), (1.0, 0.0), (0.0, -1.0)])
    ex = FormationExecutor(PATHS, [1, 2, 3], DS)
    _run_until(ex, vehicles, lambda: ex.finished)
    assert ex.result.aborted and "vehicle 3 stands 2.00 m" in ex.result.reason
    assert not any(vehicles.armed.values())
    assert not any(c == M.MAV_CMD_COMPONENT_ARM_DISARM for _, c, _ in vehicles.commands)


def test_bad_arguments():
    with pytest.raises(ValueError):
        FormationExecutor(PATHS, [1, 2], DS)
    with pytest.raises(ValueError):
        FormationExecutor(PATHS, [1, 2, 3], DS, margin=DS)
    assert math.isinf(FormationExecutor(PATHS, [1, 2, 3], DS).result.min_estimated_distance_m)
